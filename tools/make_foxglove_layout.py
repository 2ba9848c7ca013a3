"""Write docs/foxglove/hilsplc-live.json: the Foxglove layout of a live hilsplc run (docs/online.md).

Plots of v, F_hat and F_t from ``/hilsplc/image``, the status as a table (``/hilsplc/status``), the
events (``/hilsplc/events``) and the Parameters panel (tunable parameters and ``forced.SIGNAL``).
Made with the foxglove-sdk's layout types (``pip install 'hilsplc[live]'``); ``tests/test_online.py``
checks the committed file is what this script writes. Run: ``python tools/make_foxglove_layout.py``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "hilsplc-live.json"


def layout_json() -> str:
    import foxglove.layouts as fl

    def plot(title: str, *signals: str) -> object:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"/hilsplc/image.{s}", label=s) for s in signals], show_legend=True))

    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=plot("v [m/s]", "v")),
            fl.SplitItem(proportion=1, content=plot("F_hat, F_t [N]", "F_hat", "F_t")),
        ])),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=fl.TablePanel(title="status",
                                                             config=fl.TableConfig(topic_path="/hilsplc/status"))),
            fl.SplitItem(proportion=1, content=fl.TablePanel(title="events",
                                                             config=fl.TableConfig(topic_path="/hilsplc/events"))),
            fl.SplitItem(proportion=1, content=fl.ParametersPanel(title="parameters and forces")),
        ])),
    ]))
    return json.dumps(json.loads(layout.to_json()), indent=2, sort_keys=True) + "\n"


def main() -> int:
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(layout_json())
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
