# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T16:48:59+00:00'
profile: /work/main/profiles/sim-calibration.yaml
results:
  hand-eye:
    kind: hand-eye
    method: hand-eye
    date: '2026-12-15T13:26:49+00:00'
    T_E_C:
    - [-0.9999634705310861, -0.007751227765660341, 0.003602231468278471, -0.0016581849013806947]
    - [0.007729059948170973, -0.9999513557732137, -0.006127619409677353, -0.09094248149307087]
    - [0.003649552814219681, -0.006099553708029097, 0.9999747377853202, 0.058862328839540165]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {reprojection_rms_px: 1.9808023076093555, board_spread_mm: 1.2610013040572754}
    residual_after: {reprojection_rms_px: 0.21655140970446077, board_spread_mm: 0.1308620071309924}
    views:
      used: 12
      rejected: 0
      reasons: []
    extra:
      change_mm: 2.2208431284739643
      change_deg: 0.6021154742774608
      board_origin_b_m: [0.3949392623064104, -0.3250688054445904, 0.0005168669616958394]
  probe:
    kind: probe
    method: probe
    date: '2026-12-15T13:27:32+00:00'
    T_E_U:
    - [-0.9999945107494458, -0.0008270190367553866, 0.003208505959058578, 0.0002563653465294126]
    - [0.0008476836534840882, -0.9999788742644397, 0.00644456804196741, -0.00011829519154127311]
    - [0.003203108396555771, 0.006447252464172314, 0.9999740861803685, 0.17922721185861723]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {bead_rms_mm: 0.24344652853445783}
    residual_after: {bead_rms_mm: 0.09712604976106556}
    views:
      used: 14
      rejected: 2
      reasons: ['view 8: an outlier (9.86 mm from its bead after the fit)', 'view 9: an outlier (11.22
          mm from its bead after the fit)']
    extra:
      change_mm: 0.8227505422087291
      change_deg: 0.41526214842446535
      beads_b_m: [0.6799122516509746, -0.1600522065705498, 0.16322430770827837, 0.6798761522287639, -0.1300132854453205,
        0.12920818637158177]
  guide:
    kind: guide
    method: guide
    date: '2026-12-15T16:48:59+00:00'
    guide: {slope_px_per_rad: 78.48298808464206, intercept_px: 19.72043956585527, offset_rad: 0.008301137320888744}
    residual_before: {rms_deg: 0.5440732509214024, rms_px: 1.5765202196538195}
    residual_after: {rms_deg: 0.2641991499593776, rms_px: 0.9949229992865217}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7213282831756453
      beta1_deg: -13.807213102244237
      fit_rms_px: 0.476054850673404
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [61.56344724236523, 61.27009544018675, 64.03114726240943, 64.98365135611898, 65.58266389934931,
        67.47418629985924, 69.26234638593724, 70.81770793095271, 71.63157074051188, 72.95412764965087,
        74.72171233605197]
  time-offset:
    kind: time-offset
    method: time-offset
    date: '2026-12-15T13:26:44+00:00'
    time_offset_s: -0.04987577519939421
    residual_before: {rms_mm: 1.8189634379344097}
    residual_after: {rms_mm: 0.08534820826251027}
    views:
      used: 60
      rejected: 0
      reasons: []
    extra: {latency_ms: 49.875775199394205}
