# written by hilsplc calibrate (docs/calibration.md)
name: paper-fit
description: fitted by hilsplc calibrate to the targets of soils/paper-fit.targets.csv, from soil toyoura
soil:
  c: 0.0
  phi: 41.719911540866754
  n: 1.703
  k_c: 0.0
  k_phi: 122.7
  rho: 1490.0
  K: 0.05133362013870026
  a0: 0.4
  a1: 0.15
  kappa:
  - 2.1033
  - -1.9494
  - 0.8151
testbed_W: 150.0
fit:
  runs:
  - soils/paper-fit.targets.csv
  samples: 2
  scans: 2
  slip_range:
  - 0.1062
  - 0.95
  loads:
  - 150.0
  fitted:
    phi:
      value: 41.719911540866754
      stderr: 4.241062667011833e-12
      ci95:
      - 41.71991154085844
      - 41.71991154087507
      start: 38.0
    K:
      value: 0.05133362013870026
      stderr: 1.4498550093270973e-14
      ci95:
      - 0.05133362013867185
      - 0.05133362013872868
      start: 0.0283
  residuals:
    force_rms_N: 2.514816380380668e-12
    sinkage_rms_m: null
    chi2_reduced: 5.05944114162474e-21
  correlations:
    phi,K: 0.9613653102632556
  iterations: 6
  warnings:
  - '2 residuals for 2 parameters: the fit is exact, and its standard errors and intervals say nothing'
