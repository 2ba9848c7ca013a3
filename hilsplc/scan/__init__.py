"""The scan layer: the PLC-style executive that runs a built station.

:mod:`~hilsplc.scan.executive` (the scan loop and its policy), :mod:`~hilsplc.scan.plan` (what one
scan calls, resolved once), :mod:`~hilsplc.scan.lifecycle` (configure, activate and the safe
shutdown of every device), :mod:`~hilsplc.scan.overrun`, :mod:`~hilsplc.scan.health` (device
warnings), :mod:`~hilsplc.scan.timing`, :mod:`~hilsplc.scan.scheduler` (SCHED_FIFO, affinity),
:mod:`~hilsplc.scan.stop` (stop requests from signals), :mod:`~hilsplc.scan.summary` (the run
summary and status snapshots) and :mod:`~hilsplc.scan.status` (``status.json`` and the terminal line).
"""
