"""Which recorded device inputs a replay's ``--set`` would have changed in a closed loop.

A replay (:mod:`hilsplc.analysis.replay`) feeds the blocks the **recorded** device inputs: that is
right for a change whose effect never reaches the devices, and open loop for one that does. This
module works out which it is, from the station's wiring alone (no list of keys):

1. the blocks a ``--set`` changes: ``blocks.NAME`` and ``blocks.NAME.KEY`` change block ``NAME``;
   ``blocks`` (the whole section) and ``station.seed`` (the blocks' random generators) change every block;
   any other key (``record.*``, ``log.*``, ``station.name``, ``scan.duration``, ...) changes none;
2. from those blocks, through the replay's own wiring (``wiring``: the replayed station's signals
   with their writer and readers, so a block a ``--set`` adds or rewires counts as it is), every block
   that reads an output of a changed block is changed too, transitively;
3. a changed block's output that a device of the run read (the recording's ``signals``, their
   ``readers``) is a **command** to the testbed. When there is one, every signal a device of the run
   wrote (a recorded input) would have been different in a closed loop: the devices of one testbed
   are coupled through its physics (the wheel, the soil, the carriage), which the wiring cannot see.

:func:`open_loop` returns None when no ``--set`` reaches a command (the replay is exact for it), else
an :class:`OpenLoop`: the sets, the changed blocks, the commands, and the recorded inputs (the ones
a block reads first: they close the loop). Pure; no I/O.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

ALL_BLOCKS = ("blocks", "station.seed")
"""Keys that change every block (the whole section; the seed their generators are drawn from)."""


@dataclass(frozen=True)
class OpenLoop:
    """What an open-loop replay keeps as recorded although a ``--set`` would have changed it."""

    sets: tuple[str, ...]
    """The ``--set`` assignments that reach a command."""
    blocks: tuple[str, ...]
    """Every block they change (directly or through the wiring), in station order."""
    commands: tuple[tuple[str, str, tuple[str, ...]], ...]
    """(signal, the block that writes it, the devices that read it in the run)."""
    inputs: tuple[tuple[str, str, tuple[str, ...]], ...]
    """(signal, the device that wrote it in the run, the blocks that read it): those read by a block first."""

    def as_json(self) -> dict[str, Any]:
        """The summary's ``replay.open_loop``."""
        return {"sets": list(self.sets), "blocks": list(self.blocks),
                "commands": [{"signal": s, "writer": w, "devices": list(d)} for s, w, d in self.commands]}

    def inputs_json(self) -> list[dict[str, Any]]:
        """The summary's ``replay.open_loop_inputs``."""
        return [{"signal": s, "device": d, "read_by": list(r)} for s, d, r in self.inputs]

    def message(self, command: str = "hilsplc whatif") -> str:
        """The replay's warning: what the change reaches, what is kept as recorded, what to use instead."""
        cmds = "; ".join(f"{s} of blocks.{w}, read by {', '.join('devices.' + d for d in devs)}"
                         for s, w, devs in self.commands)
        loop = [f"{s} from device {d} (read by {', '.join('blocks.' + b for b in r)})" for s, d, r in self.inputs if r]
        rest = [f"{s} from device {d}" for s, d, r in self.inputs if not r]
        kept = f"{', '.join(loop)}, and {', '.join(rest)}" if loop and rest else ", ".join(loop + rest)
        return (f"--set {', '.join(self.sets)} changes what the blocks command to the devices ({cmds}): in a closed "
                f"loop the recorded inputs {kept} would have been different, but the replay feeds the blocks them "
                f"as recorded (open loop), so its result is what the blocks would have commanded on the recorded "
                f"measurements, not what the testbed would have done; for a closed-loop what-if use `{command} "
                f"RUN_DIR --set ...` (docs/whatif.md)")


def changed_blocks(key: str, blocks: Sequence[str]) -> list[str]:
    """The blocks (of ``blocks``, the station's, in order) that a ``--set`` of ``key`` changes (rule 1)."""
    key = key.strip()
    if key in ALL_BLOCKS:
        return list(blocks)
    if key.startswith("blocks."):
        name = key.split(".")[1]
        return [name] if name in blocks else []
    return []


def open_loop(sets: Sequence[str], wiring: Iterable[Any], recorded: Sequence[Mapping[str, Any]],
              blocks: Sequence[str] = ()) -> OpenLoop | None:
    """See the module docstring. ``wiring``: the replayed station's signals (objects with ``name``, ``writer``,
    ``readers``: :class:`hilsplc.station.image.SignalInfo`); ``recorded``: the run's ``signals`` (its summary's:
    mappings with ``name``, ``writer``, ``readers``); ``blocks``: the replayed station's blocks in order (the
    ones the wiring names, when not given)."""
    wired = list(wiring)
    order = list(dict.fromkeys([*blocks, *(
        x.removeprefix("blocks.") for s in wired for x in (s.writer, *s.readers) if x.startswith("blocks."))]))
    writes: dict[str, list[str]] = {}
    readers: dict[str, list[str]] = {}
    for s in wired:
        if s.writer.startswith("blocks."):
            writes.setdefault(s.writer.removeprefix("blocks."), []).append(s.name)
        readers[s.name] = [r.removeprefix("blocks.") for r in s.readers if r.startswith("blocks.")]
    device_readers = {str(s["name"]): tuple(str(r).removeprefix("devices.") for r in s.get("readers") or ()
                                            if str(r).startswith("devices."))
                      for s in recorded}
    reaching: list[str] = []
    changed: set[str] = set()
    commands: dict[str, tuple[str, str, tuple[str, ...]]] = {}
    for assignment in sets:
        todo = changed_blocks(assignment.partition("=")[0], order)
        seen: set[str] = set()
        found = False
        while todo:
            block = todo.pop()
            if block in seen:
                continue
            seen.add(block)
            for signal in writes.get(block, ()):
                todo.extend(readers.get(signal, ()))
                if device_readers.get(signal):
                    commands.setdefault(signal, (signal, block, device_readers[signal]))
                    found = True
        if found:
            reaching.append(assignment)
            changed |= seen
    if not reaching:
        return None
    inputs = [(str(s["name"]), str(s["writer"]).removeprefix("devices."), tuple(readers.get(str(s["name"]), ())))
              for s in recorded if str(s.get("writer", "")).startswith("devices.")]
    inputs.sort(key=lambda i: not i[2])  # stable: the ones a block reads first, each group in record order
    return OpenLoop(tuple(reaching), tuple(b for b in order if b in changed), tuple(commands.values()), tuple(inputs))


__all__ = ["ALL_BLOCKS", "OpenLoop", "changed_blocks", "open_loop"]
