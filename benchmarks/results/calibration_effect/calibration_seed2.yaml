# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T16:50:24+00:00'
profile: /work/main/profiles/sim-calibration.yaml
results:
  hand-eye:
    kind: hand-eye
    method: hand-eye
    date: '2026-12-15T15:13:33+00:00'
    T_E_C:
    - [-0.9999397141211853, -0.010968476558137291, 0.0005105342644508692, -0.001535431764406894]
    - [0.010968386828893097, -0.9999398295528775, -0.00017822495165413458, -0.09484518564189158]
    - [0.0005124584015801996, -0.00017261446990439594, 0.9999998537953046, 0.05908069658598063]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {reprojection_rms_px: 3.2966547996414146, board_spread_mm: 1.9824481466041741}
    residual_after: {reprojection_rms_px: 0.2259372024106408, board_spread_mm: 0.2268870955230178}
    views:
      used: 12
      rejected: 0
      reasons: []
    extra:
      change_mm: 5.165122784074904
      change_deg: 0.6292207343041606
      board_origin_b_m: [0.39503995461634317, -0.32493863162580733, 0.0004788369039018825]
  probe:
    kind: probe
    method: probe
    date: '2026-12-15T15:13:58+00:00'
    T_E_U:
    - [-0.9999969047266711, 0.0019927965255009754, -0.0014897312122044678, 0.0009156189848950006]
    - [-0.001993945960755279, -0.9999977152631047, 0.0007704856103539244, 3.3980229783761344e-05]
    - [-0.0014881923875133415, 0.0007734536690235508, 0.9999985935254306, 0.17906857373940954]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {bead_rms_mm: 0.3399446101593657}
    residual_after: {bead_rms_mm: 0.11664711926924007}
    views:
      used: 14
      rejected: 2
      reasons: ['view 8: bead not seen in the sweep', 'view 14: an outlier (8.90 mm from its bead after
          the fit)']
    extra:
      change_mm: 1.3065479939266753
      change_deg: 0.1492606042279599
      beads_b_m: [0.6799803910424455, -0.1600884690929862, 0.16314934855419827, 0.6799344469409153, -0.13007081408431678,
        0.12911697501049454]
  guide:
    kind: guide
    method: guide
    date: '2026-12-15T16:50:24+00:00'
    guide: {slope_px_per_rad: 74.6421619367546, intercept_px: 22.030159388820596, offset_rad: 0.005811393185518568}
    residual_before: {rms_deg: 0.4068722406694666, rms_px: 1.5237003056511869}
    residual_after: {rms_deg: 0.23383141293864274, rms_px: 1.112861100329916}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7552845878283438
      beta1_deg: -16.07722403984202
      fit_rms_px: 0.5261849654733594
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [61.84954761202637, 63.12781480476025, 62.74178012821041, 64.80167708689292, 65.9240828377469,
        67.15826515805702, 69.2300487771854, 69.77345536612174, 71.75445996175655, 72.8756206254335, 74.65432326105028]
  time-offset:
    kind: time-offset
    method: time-offset
    date: '2026-12-15T15:13:28+00:00'
    time_offset_s: -0.05010049997481271
    residual_before: {rms_mm: 1.7442216313984815}
    residual_after: {rms_mm: 0.06122145900832915}
    views:
      used: 60
      rejected: 12
      reasons: [12 frame(s) within search_s of the track's ends]
    extra: {latency_ms: 50.100499974812706, host_clock: 0.0}
