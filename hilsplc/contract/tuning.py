"""The tuning contract of station components: parameters that change while a run lasts.

A type declares a parameter ``Param(..., tunable=True)``; the online mode (:mod:`hilsplc.scan.online`)
validates a new value as the station file would and applies it between two scans, on the scan
thread, through :meth:`Tunable.tune`, which calls the component's ``on_tune`` hook. A type that
declares a tunable parameter and no ``on_tune`` is refused by the registry (``contract_problems``).
"""
from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar, final

from hilsplc.contract.params import Param


class Tunable:
    """The tuning part of :class:`hilsplc.contract.component.Component` (a mixin)."""

    TYPE: ClassVar[str] = ""
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    params: Mapping[str, Any]

    @classmethod
    def _tune_problems(cls) -> list[str]:
        tunable = [p.name for p in cls.PARAMS if p.tunable]
        if tunable and cls.on_tune is Tunable.on_tune:
            return [f"declares tunable parameters ({', '.join(tunable)}) but does not implement on_tune()"]
        return []

    @classmethod
    def tunables(cls) -> tuple[Param, ...]:
        """The parameters of the type that may change while a run lasts (``Param.tunable``)."""
        return tuple(p for p in cls.PARAMS if p.tunable)

    @final
    def tune(self, name: str, value: Any) -> None:
        """Change tunable parameter ``name`` to ``value`` (already validated and in the parameter's unit)
        while the run lasts; called by the executive on the scan thread, between two scans.

        ``self.params`` shows the new value when ``on_tune`` is called; when ``on_tune`` raises, the old
        value is put back and the exception propagates (the change is refused, the run goes on). A name
        that is not a tunable parameter of the type is a :class:`KeyError`."""
        if name not in {p.name for p in type(self).tunables()}:
            raise KeyError(f"{name!r} is not a tunable parameter of {self.TYPE or type(self).__name__}")
        old = self.params
        self.params = MappingProxyType({**old, name: value})
        try:
            self.on_tune(name, value)
        except BaseException:
            self.params = old
            raise

    def on_tune(self, name: str, value: Any) -> None:
        """Hook: take the new value of tunable parameter ``name`` (``self.params[name]`` already holds
        it) into whatever the per-scan path uses. It runs between two scans, must be quick, and raises
        ValueError to refuse a value its own state cannot take (the old value is then kept). A type that
        declares a tunable parameter must implement it."""
