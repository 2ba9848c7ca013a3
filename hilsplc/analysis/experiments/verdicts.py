"""Verdicts of an experiment's table rows: the paper's bands as default limits, and the user's.

Contract: :data:`PAPER_LIMITS` declares, per table kind, the limits that say "this row agrees
with the paper" (:mod:`hilsplc.analysis.limits` text), each with the rows it applies to and the
paper's statement it stands for. The band of agreement is the paper's own: :data:`PAPER_BAND`,
the average relative error of its Table 2 (5.39 %), for every "the HILS equals the actual run".

:func:`judge` evaluates them (and the user's ``--limit``, on every row that is not a reference
row, i.e. not a self-propelled run's) on a :class:`~hilsplc.analysis.experiments.tables.Table`,
and writes into each judged row ``verdict`` (PASS or FAIL) and ``limits`` (the verdicts as
dicts); a row no limit applies to gets ``verdict`` ``-``. The keys a row is judged on are its
own, and for a HILS row of a paired table also the matching self-propelled row's, prefixed
``actual_`` (``surge_relative<=actual_surge_relative``). Table 2 is judged as one row of the
comparison's figures (``v_hils``, ``v_actual``, ``relative_error``, ``f_max_hils``,
``f_max_actual``), its verdicts shown on the quantity rows they concern. A user limit naming a
key no judged row has raises :class:`~hilsplc.errors.UsageError` (:func:`check_user_limits`,
called before anything runs).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hilsplc.analysis.experiments.tables import Table
from hilsplc.analysis.limits import Limit, Verdict, check_keys, parse_limit, report

PAPER_BAND = "5.39%"
"""The paper's Table 2 average relative error: the agreement between HILS and actual runs it reports."""

Row = Mapping[str, Any]


@dataclass(frozen=True)
class RowLimit:
    """A limit, the rows it applies to (by a predicate, described in ``rows``) and the paper's statement."""

    text: str
    rows: str
    applies: Callable[[Row], bool]
    paper: str

    @property
    def limit(self) -> Limit:
        return parse_limit(self.text)


def _hils(row: Row) -> bool:
    return str(row.get("role", "hils")).lower() == "hils"


def _hils_at(omega: float) -> Callable[[Row], bool]:
    return lambda row: _hils(row) and row.get("omega") == omega


def _every(row: Row) -> bool:
    return True


PAPER_LIMITS: dict[str, tuple[RowLimit, ...]] = {
    "table2": (
        RowLimit(f"v_hils=v_actual+-{PAPER_BAND}", "Table 2", _every,
                 "Table 2: the HILS average velocity at steady state equals the actual one (1.58e-2 against 1.56e-2)"),
        RowLimit(f"relative_error<={PAPER_BAND}", "Table 2", _every,
                 "Table 2: average relative error 5.39 %"),
        RowLimit("f_max_hils>f_max_actual", "Table 2", _every,
                 "Table 2: the driving force at t = dt is larger in HILS (25.02 N) than actual (2.55 N)")),
    "loads": (
        RowLimit(f"v_ss_hils=v_ss_actual+-{PAPER_BAND}", "every load", _every,
                 "Fig. 7: the HILS velocity matches the actual one at steady state, under every load"),
        RowLimit("diverged_hils=no", "every load", _every, "Fig. 7: the HILS runs every load to its end")),
    "bar": (
        RowLimit("dip>0", "every run", _every, "Fig. 10: the velocity drops on contact with the bar"),
        RowLimit("surge>0", "every run", _every, "Fig. 10: the velocity rises when sliding off the bar"),
        RowLimit("surge_relative<=actual_surge_relative", "HILS runs", _hils,
                 "Fig. 10: the HILS velocity shows no large spikes, unlike the actual one")),
    "grid": (
        RowLimit(f"v_ss_difference=0+-{PAPER_BAND}", "HILS at 5 deg/s", _hils_at(5.0),
                 "Fig. 12: at 5 deg/s the HILS velocity equals the actual one at steady state"),
        RowLimit("diverged=no", "HILS runs", _hils, "Fig. 12: every d converges")),
    "rover": (),
}


def _table2_values(table: Table) -> dict[str, Any]:
    if len(table.rows) < 3:
        return {}
    v, err, f = table.rows[:3]
    return {"v_hils": v["hils"], "v_actual": v["actual"], "relative_error": err["hils"],
            "f_max_hils": f["hils"], "f_max_actual": f["actual"]}


_TABLE2_ROW = {"v_hils": 0, "v_actual": 0, "relative_error": 1, "f_max_hils": 2, "f_max_actual": 2}


def _contexts(kind: str, rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each row's keys, a HILS row of a paired table with its actual row's as ``actual_KEY``."""
    out = []
    for row in rows:
        ctx = dict(row)
        if kind == "bar" and _hils(row):
            ref = next((r for r in rows if r.get("condition") == row.get("condition") and not _hils(r)), {})
            ctx.update({f"actual_{k}": v for k, v in ref.items()})
        out.append(ctx)
    return out


def table_keys(kind: str) -> list[str]:
    """The keys a user limit may name on the judged rows of a table of this kind."""
    from hilsplc.analysis.experiments import tables
    if kind == "table2":
        return list(_TABLE2_ROW)
    columns = {"loads": tables.LOADS_COLUMNS, "bar": tables.BAR_COLUMNS, "grid": tables.GRID_COLUMNS,
               "rover": tables.ROVER_COLUMNS}.get(kind, [])
    keys = [c[0] for c in columns]
    return keys + (["actual_" + k for k in keys] if kind == "bar" else [])


def check_user_limits(kinds: Sequence[str], limits: Sequence[Limit]) -> None:
    """UsageError for a user limit naming a key that a table of one of ``kinds`` has not."""
    for kind in kinds:
        check_keys(limits, table_keys(kind), f"the {kind} table")


def judge(table: Table, user: Sequence[Limit] = (), *, paper: bool = True) -> list[Verdict]:
    """Judge the table's rows (module docstring), in place, with a ``verdict`` column and the table's
    :attr:`~hilsplc.analysis.experiments.tables.Table.report`; every verdict, in row order."""
    verdicts = _judge(table, user, paper)
    if verdicts:
        if table.name != "table2" and all(c[0] != "verdict" for c in table.columns):
            table.columns = [*table.columns, ("verdict", "verdict", "{}")]
        table.report = verdict_report(table)
    return verdicts


def _judge(table: Table, user: Sequence[Limit], paper: bool) -> list[Verdict]:
    declared = [(r.limit, r.applies) for r in PAPER_LIMITS.get(table.name, ())] if paper else []
    every: list[Verdict] = []
    if table.name == "table2":
        values = _table2_values(table)
        if not values:
            return every
        verdicts = [lim.check(values) for lim, _ in declared] + [lim.check(values) for lim in user]
        for i, row in enumerate(table.rows):
            mine = [v for v in verdicts if _TABLE2_ROW.get(v.key) == i]
            _mark(row, mine)
        return verdicts
    for row, ctx in zip(table.rows, _contexts(table.name, table.rows)):
        mine = [lim.check(ctx) for lim, applies in declared if applies(row)]
        if _hils(row):
            mine += [lim.check(ctx) for lim in user]
        _mark(row, mine)
        every += mine
    return every


def _mark(row: dict[str, Any], verdicts: Sequence[Verdict]) -> None:
    row["verdict"] = "-" if not verdicts else "PASS" if all(v.passed for v in verdicts) else "FAIL"
    row["limits"] = [v.as_dict() for v in verdicts]


def row_label(table: Table, row: Row) -> str:
    """A row's name in a verdict report: its first column's value (and the role of a bar row)."""
    key = table.columns[0][0]
    label = str(row.get(key))
    if table.name == "bar":
        label += f" {row.get('role')}"
    if table.name == "grid":
        label = f"{row.get('omega'):g} deg/s " + (f"d = {row.get('d'):.3f}" if row.get("d") is not None else "actual")
    return label


def verdict_report(table: Table) -> str:
    """The failed limits of each row, and the table's verdict (PASS when every judged row passed)."""
    judged = [r for r in table.rows if r.get("verdict") in ("PASS", "FAIL")]
    if not judged:
        return ""
    lines = [f"{table.name}: limits (the paper's bands, {PAPER_BAND} for 'equals'; and --limit):"]
    for row in judged:
        tail = "; ".join(f"{v['verdict']} {v['limit']} ({v['why']})" for v in row["limits"])
        lines.append(f"  {row['verdict']}  {row_label(table, row)}: {tail}")
    n_fail = sum(r["verdict"] == "FAIL" for r in judged)
    lines.append(f"{table.name}: verdict {'FAIL' if n_fail else 'PASS'} ({n_fail} of {len(judged)} rows failed)")
    return "\n".join(lines)


__all__ = ["PAPER_BAND", "PAPER_LIMITS", "RowLimit", "check_user_limits", "judge", "report", "table_keys",
           "verdict_report"]
