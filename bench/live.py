"""What the online mode costs the scan: a live server with a subscribed Foxglove client against none.

Two measurements, each side by side in one run, the variants interleaved (A B C A B C ...) so that
the machine's drift hits them alike:

1. **Per-scan cost** (virtual clock, as fast as the loop goes): sim-exp1-hils at a 1 ms period, no
   record, ``--scans`` scans per run, in three variants: ``none`` (no live server: the control
   queue's test only), ``server`` (a live server, nobody connected: the tap copies the image every
   50th scan, the pump sends it to the server's process) and ``client`` (a WebSocket client in
   another process, subscribed to every channel at ``live.rate`` 20 Hz, reading all it gets). On the
   virtual clock the scan thread never sleeps, so this is the worst case: every other thread of the
   run's process (the pump, the status writer) and the server's process compete with it for the
   two cores. The quoted cost is ``median(wall / scans)`` per
   variant and the difference to ``none`` (target: at most 3 us more per scan).
2. **At 1 kHz on the real-time clock**, ``--seconds`` per run, ``none`` against ``client`` and
   ``remote`` (the same client at nice 19, the nearest this one machine comes to a viewer on
   another machine): overruns, skipped scans, the wake-up lateness p99 and the host's steal time
   of each run (target: no overrun added).

    python bench/live.py [--scans 100000] [--repeat 5] [--seconds 10]

Needs ``pip install 'hilsplc[live]' websockets``.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from _common import ROOT, machine, median, station
from realtime import steal_ms

from hilsplc.session import Session

STATION = "stations/sim-exp1-hils.yaml"
OVERRIDES = ["scan.period=0.001", "live.forceable=[F_vir]", "scan.overrun.max_consecutive=1000000",
             "scan.overrun.max_scan_periods=1000"]


def client(url: str) -> None:
    """The client process: subscribe to every channel, read until killed; 'ready' once subscribed."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    with connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        subscribed = False
        n = 0
        while True:
            try:
                msg = ws.recv()
            except ConnectionClosed:  # the run ended
                return
            if isinstance(msg, str):
                data = json.loads(msg)
                if data.get("op") == "advertise" and not subscribed:
                    subs = [{"id": k, "channelId": ch["id"]} for k, ch in enumerate(data["channels"], 1)]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed = True
                    print("ready", flush=True)
            else:
                n += 1


def one(kind: str, scans: int, clock: str, seconds: float) -> dict:
    st = station(STATION, OVERRIDES)
    session = Session(st, clock=clock)  # type: ignore[arg-type]
    duration = scans * st.scan.period if clock == "virtual" else seconds
    exe = session.executive(duration=duration, record=False)
    server = proc = None
    if kind != "none":
        from hilsplc.online.live import LiveServer

        server = LiveServer(exe, port=0, rate=20.0)
        url = server.start()
        if kind in ("client", "remote"):
            # "remote": the viewer at nice 19, as if it ran on another machine (it still takes CPU here)
            nice = ["nice", "-n", "19"] if kind == "remote" else []
            proc = subprocess.Popen([*nice, sys.executable, __file__, "--client", url], stdout=subprocess.PIPE,
                                    text=True)
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
            time.sleep(0.2)  # the subscription reaches the server
    try:
        steal0 = steal_ms()
        t0 = time.perf_counter()
        result = exe.run()
        wall = time.perf_counter() - t0
        stolen = steal_ms() - steal0
    finally:
        if server is not None:
            server.close()
        if proc is not None:
            proc.kill()
            proc.wait()
    s = result.summary
    return {"kind": kind, "per_scan_us": wall / result.scans * 1e6, "scans": result.scans,
            "overruns": s["timing"]["overruns"], "skipped": s["skipped_scans"],
            "late_p99_us": s["timing"]["lateness"].get("p99"), "ended": result.ended, "steal_ms": stolen}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--realtime-runs", type=int, default=None, help="1 kHz runs of each (default repeat // 2)")
    ap.add_argument("--realtime-only", action="store_true", help="only the 1 kHz measurement")
    ap.add_argument("--client", metavar="URL", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client:
        client(args.client)
        return
    print(f"# the online mode's cost per scan ({machine()})")
    rt_runs = args.realtime_runs or max(1, args.repeat // 2)
    if not args.realtime_only:
        per_scan(args)
    print(f"\n1 kHz on the real-time clock, {args.seconds:g} s per run, {rt_runs} runs of each, interleaved")
    rt: dict[str, list[dict]] = {"none": [], "client": [], "remote": []}
    for _ in range(rt_runs):
        for k in rt:
            rt[k].append(one(k, 0, "realtime", args.seconds))
    for k, runs in rt.items():
        print(f"  {k:<7} overruns {[r['overruns'] for r in runs]}, skipped {[r['skipped'] for r in runs]}, "
              f"lateness p99 {[round(r['late_p99_us'] or 0, 1) for r in runs]} us, "
              f"host steal {[round(r['steal_ms']) for r in runs]} ms")
    for k in ("client", "remote"):
        added = median([r["overruns"] for r in rt[k]]) - median([r["overruns"] for r in rt["none"]])
        print(f"result (1 kHz, {k}): median overruns per run minus those without a live server: {added:+g} "
              f"({'PASS' if added <= 0 else 'overruns added'})")


def per_scan(args: argparse.Namespace) -> None:
    print(f"sim-exp1-hils at 1 ms, no record; {args.scans:,} scans per virtual-clock run, {args.repeat} runs "
          f"of each, interleaved")
    kinds = ("none", "server", "client")
    got: dict[str, list[dict]] = {k: [] for k in kinds}
    for _ in range(args.repeat):
        for k in kinds:
            got[k].append(one(k, args.scans, "virtual", 0.0))
    base = median([r["per_scan_us"] for r in got["none"]])
    for k in kinds:
        m = median([r["per_scan_us"] for r in got[k]])
        extra = f", {m - base:+.2f} us against none" if k != "none" else ""
        print(f"  {k:<7} median {m:.2f} us per scan{extra}")
    diff = median([r["per_scan_us"] for r in got["client"]]) - base
    print(f"result (per scan): client subscribed at 20 Hz costs {diff:+.2f} us per scan (target <= 3 us): "
          f"{'PASS' if diff <= 3 else 'ABOVE TARGET'}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
