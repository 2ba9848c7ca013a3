"""The online mode's servers: the control socket (:mod:`hilsplc.online.control`) and the Foxglove live
server (:mod:`hilsplc.online.live`). Both hand requests to the run's :class:`hilsplc.scan.online.Online`,
which applies them at scan boundaries; neither runs on the scan thread. See ``docs/online.md``."""
