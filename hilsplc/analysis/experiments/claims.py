"""What the experiments show, as data: each claim a predicate over fresh runs' tables, the paper's statement beside it.

Contract: :data:`CLAIMS` is every qualitative statement ``docs/experiments.md`` and the README's
experiment rows make. A :class:`Claim` has a fixed text (what is claimed, in the positive), the
paper's statement it answers, a predicate over the :data:`Evidence` (the tables of fresh runs,
by :data:`RUN_SETS` name) and a formatter of the numbers that decide it. :func:`evaluate` gives,
for each claim, a :class:`Finding`: holds or does not hold, and that evidence. Nothing here is
hand-written about the runs' numbers: the text states the claim, the evaluation decides it.

:data:`RUN_SETS` are the runs the claims read: the four experiments as shipped, and the variants
that a claim needs to be decided (Exp. 4 without the force sensor's noise, Exp. 4 with a slow
carriage servo, Exp. 1 and 2 on the paper-fit soil), each ``(experiment, overrides)``.
``tools/make_experiments_doc.py`` runs them, evaluates the claims, prints them as holds / does not
hold, and writes ``docs/experiments/claims.json``; ``tests/test_experiment.py`` re-runs them and
fails when a printed verdict or its evidence differs from the fresh evaluation.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilsplc.analysis.experiments.tables import Table

Evidence = Mapping[str, Table]

BAND = 0.0539
"""The paper's Table 2 average relative error: the agreement it reports between HILS and actual runs."""
VARIES = 1e-3
"""A steady velocity that changes by more than this fraction across d varies with d."""

RUN_SETS: dict[str, tuple[str, tuple[str, ...]]] = {
    "exp1": ("exp1", ()), "exp2": ("exp2", ()), "exp3": ("exp3", ()), "exp4": ("exp4", ()),
    "exp4-noise0": ("exp4", ("devices.force.noise=0",)),
    "exp4-servo": ("exp4", ("devices.testbed.tau_servo=0.5",)),
    "exp1-paper-fit": ("exp1", ("devices.testbed.soil=paper-fit", "devices.testbed.W=150.0")),
    "exp2-paper-fit": ("exp2", ("devices.testbed.soil=paper-fit", "devices.testbed.W=150.0")),
}
"""The runs the claims read: name -> (experiment, overrides of every station). The paper-fit sets are what
``hilsplc experiment EXP --soil paper-fit`` runs (a test checks they are the same)."""


@dataclass(frozen=True)
class Claim:
    """A statement about the runs: ``text`` is decided by ``holds`` over the evidence; ``numbers`` shows why."""

    id: str
    experiment: str
    text: str
    paper: str
    holds: Callable[[Evidence], bool]
    numbers: Callable[[Evidence], str]
    readme: bool = False
    why: str = ""


@dataclass(frozen=True)
class Finding:
    claim: Claim
    holds: bool
    evidence: str

    @property
    def word(self) -> str:
        return "holds" if self.holds else "does not hold"

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.claim.id, "experiment": self.claim.experiment, "text": self.claim.text,
                "paper": self.claim.paper, "holds": self.holds, "evidence": self.evidence, "why": self.claim.why}


def pct(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x * 100:.{digits}f} %"


def _rows(t: Table, **match: Any) -> list[dict[str, Any]]:
    return [r for r in t.rows if all(r.get(k) == v for k, v in match.items())]


# Exp. 1 ------------------------------------------------------------------------------------------------

def _t2(e: Evidence, key: str = "exp1") -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    v, err, f = e[key].rows[:3]
    return v, err, f


def _v_close(e: Evidence) -> float:
    v = _t2(e)[0]
    return abs(v["hils"] - v["actual"]) / abs(v["actual"])


# Exp. 2 ------------------------------------------------------------------------------------------------

def _pulled(t: Table) -> list[dict[str, Any]]:
    return [r for r in t.rows if isinstance(r["v_ss_actual"], float) and r["v_ss_actual"] > 0]


def _faulted(t: Table) -> list[str]:
    return [r["load"] for r in t.rows if str(r["hils_ended"]).startswith("fault")]


def _ran(t: Table) -> list[dict[str, Any]]:
    return [r for r in t.rows if r["hils_ended"] == "duration"]


def _worst(rows: Sequence[Mapping[str, Any]], key: str) -> float:
    return max((abs(r[key]) for r in rows if isinstance(r.get(key), float)), default=float("inf"))


def _loads_list(loads: Sequence[str]) -> str:
    return ", ".join(loads) + " N" if loads else "none"


# Exp. 3 ------------------------------------------------------------------------------------------------

def _bar(e: Evidence, condition: str, role: str) -> dict[str, Any]:
    return _rows(e["exp3"], condition=condition, role=role)[0]


CONDITIONS = ("surface", "half-buried")


def _smaller(e: Evidence, key: str) -> bool:
    return all(_bar(e, c, "HILS")[key] < _bar(e, c, "actual")[key] for c in CONDITIONS)


def _spikes(e: Evidence, key: str) -> str:
    return "; ".join(f"{c}: HILS {pct(_bar(e, c, 'HILS')[key], 1)} against actual {pct(_bar(e, c, 'actual')[key], 1)}"
                     for c in CONDITIONS)


# Exp. 4 ------------------------------------------------------------------------------------------------

def _grid(e: Evidence, key: str, omega: float) -> list[dict[str, Any]]:
    return [r for r in e[key].rows if r["omega"] == omega and r["role"] == "hils"]


def _falls(rows: Sequence[Mapping[str, Any]], key: str) -> bool:
    """Falls at every step (strictly)."""
    values = [r[key] for r in rows]
    return all(isinstance(v, float) for v in values) and all(b < a for a, b in zip(values, values[1:]))


def _never_rises(rows: Sequence[Mapping[str, Any]], key: str, floor: float = 0.01) -> bool:
    """Never rises from step to step, and starts above ``floor`` (so it has something to fall from)."""
    values = [r[key] for r in rows]
    return (all(isinstance(v, float) for v in values) and values[0] > floor
            and all(b <= a for a, b in zip(values, values[1:])))


def _sinkage_gap(e: Evidence) -> str:
    gaps = [r["sinkage_hils"] - r["sinkage_actual"] for r in _ran(e["exp2"])]
    return f"HILS minus actual {min(gaps):+.3f} to {max(gaps):+.3f} mm where the HILS ran its duration"


def _series(rows: Sequence[Mapping[str, Any]], key: str) -> str:
    return " / ".join(pct(r[key]) for r in rows)


def _spread(rows: Sequence[Mapping[str, Any]]) -> float:
    v = [r["steady_velocity"] for r in rows]
    return (max(v) - min(v)) / abs(sum(v) / len(v))


def _overshoots(e: Evidence, key: str) -> str:
    return "; ".join(f"{w:g} deg/s, d = 0.990 ... 0.998: {_series(_grid(e, key, w), 'overshoot')}" for w in (5.0, 15.0))


def _settling(e: Evidence) -> str:
    parts = []
    for w in (5.0, 15.0):
        rows = _grid(e, "exp4", w)
        parts.append(f"{w:g} deg/s: " + " / ".join(f"{r['settling_time']:.1f}" for r in rows) + " s")
    return "; ".join(parts) + " (2 % settling time, d = 0.990 ... 0.998)"


def _vary(e: Evidence, key: str) -> str:
    rows = _grid(e, key, 15.0)
    return (f"15 deg/s: {rows[0]['steady_velocity']:.4e} m/s at d = 0.990 to {rows[-1]['steady_velocity']:.4e} at "
            f"0.998, a spread of {pct(_spread(rows), 3)} (varies: more than {pct(VARIES, 1)})")


CLAIMS: tuple[Claim, ...] = (
    Claim("exp1.velocity", "exp1", f"the HILS steady velocity equals the self-propelled run's within {pct(BAND)}",
          "Table 2: 1.58e-2 m/s (HILS) against 1.56e-2 m/s (actual)",
          lambda e: _v_close(e) <= BAND,
          lambda e: f"{_t2(e)[0]['hils']:.3e} against {_t2(e)[0]['actual']:.3e} m/s, {pct(_v_close(e), 3)} apart",
          readme=True),
    Claim("exp1.error", "exp1", f"the average relative error is at most the paper's {pct(BAND)}",
          "Table 2: 5.39 %", lambda e: _t2(e)[1]["hils"] <= BAND, lambda e: pct(_t2(e)[1]["hils"]), readme=True),
    Claim("exp1.force_hils", "exp1", "the driving force at t = dt is larger in the HILS than in the self-propelled run",
          "Table 2: 25.02 N (HILS) against 2.55 N (actual)",
          lambda e: _t2(e)[2]["hils"] > _t2(e)[2]["actual"],
          lambda e: f"{_t2(e)[2]['hils']:.2f} N against {_t2(e)[2]['actual']:.2f} N", readme=True,
          why="the HILS starts the carriage from rest while the wheel turns, so the wheel slips fully at the first "
              "scans"),
    Claim("exp1.force_actual", "exp1", "the self-propelled run's force at t = dt is within 50 % of the paper's 2.55 N",
          "Table 2: 2.55 N (actual)", lambda e: abs(_t2(e)[2]["actual"] - 2.55) <= 0.5 * 2.55,
          lambda e: f"{_t2(e)[2]['actual']:.2f} N",
          why="the simulated free carriage reaches its steady slip within the first scans, so its first measured "
              "force is already near the drawbar pull that balances F_D"),

    Claim("exp2.every_load", "exp2", f"under every load the HILS steady velocity equals the self-propelled run's "
          f"within {pct(BAND)}", "Fig. 7: the HILS velocity matches the actual one at steady state",
          lambda e: all(isinstance(r["v_ss_difference"], float) and abs(r["v_ss_difference"]) <= BAND
                        for r in e["exp2"].rows),
          lambda e: f"the HILS runs under {_loads_list(_faulted(e['exp2']))} end by a fault before steady state",
          readme=True),
    Claim("exp2.pulled", "exp2", f"under the loads the simulated wheel pulls, the HILS steady velocity equals the "
          f"self-propelled run's within {pct(BAND)}",
          "Fig. 7: the HILS velocity matches the actual one at steady state",
          lambda e: bool(_pulled(e["exp2"])) and _worst(_pulled(e["exp2"]), "v_ss_difference") <= BAND,
          lambda e: f"{_loads_list([r['load'] for r in _pulled(e['exp2'])])}: at most "
                    f"{pct(_worst(_pulled(e['exp2']), 'v_ss_difference'), 3)} apart", readme=True),
    Claim("exp2.stall", "exp2", "under the other loads the self-propelled carriage stalls (steady velocity 0 m/s)",
          "Fig. 7 (no stall reported)",
          lambda e: all(r["v_ss_actual"] == 0.0 for r in e["exp2"].rows if r not in _pulled(e["exp2"])),
          lambda e: _loads_list([r["load"] for r in e["exp2"].rows if r not in _pulled(e["exp2"])]), readme=True,
          why="the spring is a cable, slack behind its attach point: the carriage that cannot pull it stays"),
    Claim("exp2.vibration", "exp2", "the HILS ends by the guard's fault exactly under the loads the paper says vibrate "
          "(28.4 and 46.1 N)", "Fig. 7, 8: under 28.4 N and 46.1 N the HILS velocity vibrates significantly",
          lambda e: _faulted(e["exp2"]) == ["28.4", "46.1"],
          lambda e: "faults under " + ", ".join(
              f"{r['load']} N ({r['hils_ended'].partition(' at ')[2]})" for r in e["exp2"].rows
              if str(r["hils_ended"]).startswith("fault")), readme=True,
          why="Eq. 1 subtracts a constant F_D whatever the direction of motion, so under a load the wheel cannot pull "
              "the computed velocity turns backwards and chatters around v = 0 until the divergence guard ends the "
              "run: a stall of the paper's model (no static friction in Eq. 1), not a vibration of the rig"),
    Claim("exp2.not_diverged", "exp2", "no HILS run that runs its duration is flagged diverged, however large its "
          "first scans' transient", "Fig. 7: the HILS converges", lambda e: not any(
              r["diverged_hils"] for r in _ran(e["exp2"])),
          lambda e: "largest HILS overshoot of those runs " + pct(_worst(_ran(e["exp2"]), "overshoot_hils"), 1)),
    Claim("exp2.sinkage", "exp2", "the HILS sinkage is smaller than the self-propelled run's",
          "Fig. 8: the HILS sinkage is smaller than the actual one",
          lambda e: all(r["sinkage_hils"] < r["sinkage_actual"] - 0.01 for r in _ran(e["exp2"])),
          _sinkage_gap,
          why="the paper explains its difference by the spring's moment on the moving frame, which the simulated "
              "testbed does not model"),

    Claim("exp3.contact", "exp3", "in both conditions both runs' velocity drops on contact and rises sliding off",
          "Fig. 10: the velocity drops on contact with the bar and rises when sliding off",
          lambda e: all(r["dip"] > 0 and r["surge"] > 0 for r in e["exp3"].rows),
          lambda e: "dips " + _spikes(e, "dip_relative"), readme=True),
    Claim("exp3.dip", "exp3", "the HILS dip is smaller than the self-propelled run's in both conditions",
          "Fig. 10: the HILS velocity shows no large spikes, unlike the actual one",
          lambda e: _smaller(e, "dip_relative"), lambda e: _spikes(e, "dip_relative") + " (of the velocity before)",
          readme=True),
    Claim("exp3.surge", "exp3", "the HILS surge is smaller than the self-propelled run's in both conditions",
          "Fig. 10: the HILS velocity shows no large spikes, unlike the actual one",
          lambda e: _smaller(e, "surge_relative"), lambda e: _spikes(e, "surge_relative") + " (of the velocity before)",
          readme=True),

    Claim("exp4.equal5", "exp4", f"at 5 deg/s the HILS steady velocity equals the self-propelled run's within "
          f"{pct(BAND)} for every d", "Fig. 12: at 5 deg/s the HILS velocity equals the actual one at steady state",
          lambda e: _worst(_grid(e, "exp4", 5.0), "v_ss_difference") <= BAND,
          lambda e: f"at most {pct(_worst(_grid(e, 'exp4', 5.0), 'v_ss_difference'), 3)} apart", readme=True),
    Claim("exp4.overshoot", "exp4",
          "without the force sensor's noise the overshoot at 5 deg/s falls at every step of d",
          "Fig. 12: at 5 deg/s the overshoot decreases as d increases",
          lambda e: _falls(_grid(e, "exp4-noise0", 5.0), "overshoot"),
          lambda e: f"noise-free: {_overshoots(e, 'exp4-noise0')}; with the shipped noise: {_overshoots(e, 'exp4')}",
          readme=True, why="with the shipped noise the overshoot falls with d only because a larger d filters the "
                           "noise more; the loop itself is overdamped"),
    Claim("exp4.vary15", "exp4", "at 15 deg/s the steady velocity varies with d", "Fig. 12: at 15 deg/s the steady "
          "velocity varies with d", lambda e: _spread(_grid(e, "exp4", 15.0)) > VARIES, lambda e: _vary(e, "exp4"),
          readme=True, why="the computed velocity stops changing only where F_hat = F_D, whatever d: d sets how fast "
                           "the loop settles, not where"),
    Claim("exp4.settling", "exp4", "a larger d settles later, at both speeds", "Sec. 4.4: as d increases the "
          "overshoot decreases and the velocity converges quickly", lambda e: all(
              all(b["settling_time"] > a["settling_time"] for a, b in zip(rows, rows[1:]))
              for rows in (_grid(e, "exp4", 5.0), _grid(e, "exp4", 15.0))), _settling, readme=True),
    Claim("exp4.servo_overshoot", "exp4", "with a slow carriage servo (tau_servo 0.5 s) the overshoot at 5 deg/s "
          "falls at every step of d, and at 15 deg/s it never rises with d", "Fig. 12: the overshoot decreases as d "
          "increases", lambda e: _falls(_grid(e, "exp4-servo", 5.0), "overshoot")
          and _never_rises(_grid(e, "exp4-servo", 15.0), "overshoot"),
          lambda e: _overshoots(e, "exp4-servo"), readme=True),
    Claim("exp4.servo_vary15", "exp4", "with the slow carriage servo the steady velocity at 15 deg/s varies with d",
          "Fig. 12: at 15 deg/s the steady velocity varies with d",
          lambda e: _spread(_grid(e, "exp4-servo", 15.0)) > VARIES, lambda e: _vary(e, "exp4-servo"), readme=True),

    Claim("fit.exp1", "paper-fit", "on the paper-fit soil the HILS steady velocity is within 5 % of the paper's "
          "1.56e-2 m/s", "Table 2: 1.56e-2 m/s (actual)",
          lambda e: abs(_t2(e, "exp1-paper-fit")[0]["hils"] - 1.56e-2) <= 0.05 * 1.56e-2,
          lambda e: f"{_t2(e, 'exp1-paper-fit')[0]['hils']:.4e} m/s, "
                    f"{pct(abs(_t2(e, 'exp1-paper-fit')[0]['hils'] - 1.56e-2) / 1.56e-2)} off"),
    Claim("fit.travel", "paper-fit", "on the paper-fit soil the wheel travels under every load, HILS and "
          "self-propelled", "Fig. 7: the wheel travels under every load",
          lambda e: len(_pulled(e["exp2-paper-fit"])) == len(e["exp2-paper-fit"].rows)
          == len(_ran(e["exp2-paper-fit"])),
          lambda e: f"{len(_pulled(e['exp2-paper-fit']))} of {len(e['exp2-paper-fit'].rows)} loads"),
    Claim("fit.falls", "paper-fit", "on the paper-fit soil the HILS steady velocity falls as the load rises",
          "Fig. 7: the velocity falls with the load",
          lambda e: _falls(e["exp2-paper-fit"].rows, "v_ss_hils"),
          lambda e: f"from {e['exp2-paper-fit'].rows[0]['v_ss_hils']:.3e} to "
                    f"{e['exp2-paper-fit'].rows[-1]['v_ss_hils']:.3e} m/s"),
    Claim("fit.not_diverged", "paper-fit", "no HILS run on the paper-fit soil is flagged diverged",
          "Fig. 7: the HILS converges", lambda e: not any(r["diverged_hils"] for r in e["exp2-paper-fit"].rows),
          lambda e: "steady-state standard deviations " + " / ".join(
              f"{r['sd_hils']:.1e}" for r in e["exp2-paper-fit"].rows) + " m/s"),
)


def evaluate(evidence: Evidence, claims: Sequence[Claim] = CLAIMS) -> list[Finding]:
    """Each claim decided on the evidence (module docstring)."""
    return [Finding(c, bool(c.holds(evidence)), c.numbers(evidence)) for c in claims]


def render(finding: Mapping[str, Any]) -> str:
    """A finding (:meth:`Finding.as_dict`) as the doc's sentence: the claim, its verdict, the numbers, the paper."""
    verdict = "Holds" if finding["holds"] else "Does not hold"
    why = f" Why: {finding['why']}." if finding.get("why") else ""
    return (f"- **{verdict}**: {finding['text']} ({finding['evidence']}). Paper: {finding['paper']}.{why}")


def gather(work: Path, sets: Mapping[str, tuple[str, tuple[str, ...]]] | None = None,
           workers: int | None = None) -> dict[str, Table]:
    """Run every run set (:data:`RUN_SETS`) into ``work/NAME`` without figures; their tables by name."""
    from hilsplc.analysis.experiments.runner import run_experiments
    return {name: run_experiments(exp, work / name, overrides=overrides, figures=False, workers=workers)
            .tables[exp] for name, (exp, overrides) in (sets or RUN_SETS).items()}
