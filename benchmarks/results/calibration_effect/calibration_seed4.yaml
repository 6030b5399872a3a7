# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T16:51:48+00:00'
profile: /work/main/profiles/sim-calibration.yaml
results:
  hand-eye:
    kind: hand-eye
    method: hand-eye
    date: '2026-12-15T14:14:03+00:00'
    T_E_C:
    - [-0.9999981069506344, -0.0011308464954195322, 0.0015834397216008833, 0.00390016803126601]
    - [0.0011363622320331524, -0.9999932753153459, 0.00348683308532237, -0.08723429485442662]
    - [0.0015794860004934368, 0.003488625845671537, 0.9999926673299578, 0.06142318327357015]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {reprojection_rms_px: 3.8037301351232458, board_spread_mm: 2.1988712970673494}
    residual_after: {reprojection_rms_px: 0.1615669524793327, board_spread_mm: 0.1577205099548013}
    views:
      used: 12
      rejected: 0
      reasons: []
    extra:
      change_mm: 4.988575573701406
      change_deg: 0.22882778970181078
      board_origin_b_m: [0.39504430333266594, -0.32496324519868736, 0.0005896831254081134]
  probe:
    kind: probe
    method: probe
    date: '2026-12-15T14:14:36+00:00'
    T_E_U:
    - [-0.9999848967907958, -0.005495582992879046, -6.897731558617652e-05, -4.002676888849242e-05]
    - [0.005495946844150547, -0.9999564772015901, -0.007539116053784927, -0.00048611502773920136]
    - [-2.7542475533853565e-05, -0.007539381284597865, 0.9999715780817261, 0.18012851222927362]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {bead_rms_mm: 0.2561372832627541}
    residual_after: {bead_rms_mm: 0.09449973878329541}
    views:
      used: 13
      rejected: 3
      reasons: ['view 8: bead not seen in the sweep', 'view 9: bead not seen in the sweep', 'view 7: an
          outlier (0.33 mm from its bead after the fit)']
    extra:
      change_mm: 0.5044059431592912
      change_deg: 0.5345685707148897
      beads_b_m: [0.6799946199771018, -0.16008507287129597, 0.16303873374941297, 0.679889959293935, -0.13020663617492295,
        0.1290709088962155]
  guide:
    kind: guide
    method: guide
    date: '2026-12-15T16:51:48+00:00'
    guide: {slope_px_per_rad: 72.75957477299158, intercept_px: 21.584847793669542, offset_rad: -0.013853350684064377}
    residual_before: {rms_deg: 0.8308157937454133, rms_px: 0.4901186986233596}
    residual_after: {rms_deg: 0.24542623124998864, rms_px: 1.000063602723819}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7789442052318132
      beta1_deg: -16.434576024403846
      fit_rms_px: 0.42005945851457666
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [59.75061531868186, 60.92246142158618, 62.37387636616995, 63.58050675080442, 64.02422639483548,
        65.90215763947455, 67.7495231238059, 68.30434773768557, 70.75539779780698, 71.08355459903281,
        71.89590330426934]
  time-offset:
    kind: time-offset
    method: time-offset
    date: '2026-12-15T14:13:59+00:00'
    time_offset_s: -0.050325224750231205
    residual_before: {rms_mm: 1.72812021026234}
    residual_after: {rms_mm: 1.0276646123362565}
    views:
      used: 60
      rejected: 0
      reasons: []
    extra: {latency_ms: 50.32522475023121, host_clock: 0.0}
