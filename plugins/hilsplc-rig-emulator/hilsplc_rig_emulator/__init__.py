"""hilsplc-rig-emulator: the simulated single-wheel testbed served through the real protocols.

A tool, not a plugin: ``python -m hilsplc_rig_emulator`` runs :class:`EmulatedRig` (the soil
physics of :mod:`.physics` coupled to the Leptrino, CiA 402 over slcan and serial-scale emulators)
for ``stations/emulated-rig.yaml``; see the package README.
"""
from .physics import RigParams, SoilPhysics
from .rig import Coupling, DriveScaling, EmulatedRig

__all__ = ["Coupling", "DriveScaling", "EmulatedRig", "RigParams", "SoilPhysics"]
