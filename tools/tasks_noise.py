"""What averaging a 1 kHz force sensor into the 10 Hz HILS loop does to Exp. 1's velocity noise.

    python tools/tasks_noise.py [--seeds 5] [--markdown]     # about 10 s

Runs, for each seed, on the virtual clock and for the station's 60 s:

* ``sim-exp1-hils.yaml``: one task at 10 Hz, one raw force sample per scan (``noise: 0.05 N``);
* ``sim-exp1-hils-1khz-sensor.yaml``: the sensor in a 1 kHz task, ``hils.mean`` of its last 100
  samples read by the 10 Hz task;

each also with the sensor's noise off (``devices.force.noise=0``). The velocity noise of a
station is the standard deviation, over the steady window (t from 10 s to the end), of ``v`` of
the noisy run minus ``v`` of the same station without noise: what the sensor's noise alone puts
into the computed velocity. The same for ``F_hat`` as the 10 Hz loop sees it. Also printed: each
station's steady velocity (the mean of ``v`` over the window, noisy run) and Table 2's relative
error against the self-propelled run (``sim-exp1-actual.yaml``), to show the filter's lag does
not move the result. ``docs/tasks.md`` quotes the ``--markdown`` output; ``tests/test_tasks_doc.py``
checks that it is the output of this script.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from hilsplc.analysis.compare import compare  # noqa: E402
from hilsplc.analysis.runs import load_run  # noqa: E402
from hilsplc.session import Session  # noqa: E402

RAW = ROOT / "stations/sim-exp1-hils.yaml"
MEAN = ROOT / "stations/sim-exp1-hils-1khz-sensor.yaml"
ACTUAL = ROOT / "stations/sim-exp1-actual.yaml"
STEADY_FROM = 10.0


def _run(station: Path, out: Path, seed: int, overrides: list[str]):
    session = Session(station, overrides=overrides, seed=seed)
    result = session.executive(out, duration=None).run()
    if result.exit_code:
        raise SystemExit(f"{station.name}: {result.reason}")
    return load_run(out)


def measure(seeds: int) -> dict[str, dict[str, list[float]]]:
    """Per station (``raw``, ``mean``): per seed, the velocity and force noise [m/s, N], v_ss and the error."""
    out: dict[str, dict[str, list[float]]] = {k: {"v_noise": [], "F_noise": [], "v_ss": [], "error": []}
                                             for k in ("raw", "mean")}
    with tempfile.TemporaryDirectory(prefix="hilsplc-tasks-") as tmp:
        base = Path(tmp)
        actual = _run(ACTUAL, base / "actual", 1, [])
        for seed in range(1, seeds + 1):
            for key, station in (("raw", RAW), ("mean", MEAN)):
                noisy = _run(station, base / f"{key}-{seed}", seed, [])
                clean = _run(station, base / f"{key}-{seed}-clean", seed, ["devices.force.noise=0"])
                w = noisy.t >= STEADY_FROM
                out[key]["v_noise"].append(float(np.std(noisy.signal("v")[w] - clean.signal("v")[w])))
                out[key]["F_noise"].append(float(np.std(noisy.signal("F_hat")[w] - clean.signal("F_hat")[w])))
                out[key]["v_ss"].append(float(np.mean(noisy.signal("v")[w])))
                out[key]["error"].append(compare(noisy, actual).relative_error)
    return out


def report(m: dict[str, dict[str, list[float]]], markdown: bool) -> str:
    med = {k: {q: statistics.median(v) for q, v in d.items()} for k, d in m.items()}
    n = len(m["raw"]["v_noise"])
    rows = [("one raw sample per 10 Hz scan (sim-exp1-hils)", med["raw"]),
            ("mean of 100 samples at 1 kHz (sim-exp1-hils-1khz-sensor)", med["mean"])]
    ratio_v = statistics.median(a / b for a, b in zip(m["raw"]["v_noise"], m["mean"]["v_noise"]))
    ratio_f = statistics.median(a / b for a, b in zip(m["raw"]["F_noise"], m["mean"]["F_noise"]))
    lines = []
    if markdown:
        lines += ["| F_hat seen by the 10 Hz loop | velocity noise [m/s] | F_hat noise [N] | v_ss [m/s] | "
                  "Table 2 error |", "|---|---|---|---|---|"]
        for label, r in rows:
            lines.append(f"| {label} | {r['v_noise']:.3e} | {r['F_noise']:.4f} | {r['v_ss']:.4e} | "
                         f"{100 * r['error']:.2f} % |")
        lines.append("")
        lines.append(f"Medians over {n} seeds; the noise is the standard deviation over t >= {STEADY_FROM:g} s of the "
                     f"noisy run minus the same station without noise. Averaging cuts the velocity noise "
                     f"{ratio_v:.1f}x and the force noise {ratio_f:.1f}x (medians of the per-seed ratios; "
                     f"sqrt(100) = 10 for white noise).")
    else:
        for label, r in rows:
            lines.append(f"{label}: velocity noise {r['v_noise']:.3e} m/s, F_hat noise {r['F_noise']:.4f} N, "
                         f"v_ss {r['v_ss']:.4e} m/s, Table 2 error {100 * r['error']:.2f} %")
        lines.append(f"averaging cuts the velocity noise {ratio_v:.1f}x, the force noise {ratio_f:.1f}x "
                     f"(medians over {n} seeds)")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    print(report(measure(args.seeds), args.markdown))


if __name__ == "__main__":
    main()
