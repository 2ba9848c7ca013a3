# Toyoura sand as the simulated testbed has it by default (docs/physics.md: the Ishigami 2007
# lineage of parameters). Units: c [Pa], phi [deg], rho [kg/m^3], K [m]; the others are numbers.
name: toyoura
description: Toyoura sand, the defaults of sim.testbed and rover.virtual_wheels
soil: {c: 0.0, phi: 38.0, n: 1.703, k_c: 0.0, k_phi: 122.7, rho: 1490.0, K: 0.0283, a0: 0.40, a1: 0.15,
       kappa: [2.1033, -1.9494, 0.8151]}
