"""The station layer: from a YAML station file to a built, wired set of components.

:mod:`~hilsplc.station.yamlsrc` (YAML with file:line:col locations), :mod:`~hilsplc.station.registry`
(the plugin registry: entry points through pluggy), :mod:`~hilsplc.station.instances` (the keys
every device and block instance has), :mod:`~hilsplc.station.spec` (the station file's sections,
checked), :mod:`~hilsplc.station.image` (the process image and its wiring) and
:mod:`~hilsplc.station.assembly` (building the components of a station). Above
:mod:`hilsplc.contract`, below :mod:`hilsplc.scan`.
"""
