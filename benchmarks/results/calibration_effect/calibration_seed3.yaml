# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T16:51:06+00:00'
profile: /work/main/profiles/sim-calibration.yaml
results:
  hand-eye:
    kind: hand-eye
    method: hand-eye
    date: '2026-12-15T14:04:35+00:00'
    T_E_C:
    - [-0.9999997386253768, 0.00012799438187291104, -0.0007115944180793836, 0.004120980237326457]
    - [-0.00011955206544212055, -0.9999297630846439, -0.011851354555116935, -0.0914241951448183]
    - [-0.0007130613446831121, -0.011851266384891168, 0.9999295170303718, 0.06228600964634807]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {reprojection_rms_px: 4.252876874351082, board_spread_mm: 2.45620936533214}
    residual_after: {reprojection_rms_px: 0.20739682681427637, board_spread_mm: 0.3080028757520939}
    views:
      used: 12
      rejected: 0
      reasons: []
    extra:
      change_mm: 4.923073230224762
      change_deg: 0.6803084680626346
      board_origin_b_m: [0.39493491088783406, -0.32505335784053413, 0.00046436299095463916]
  probe:
    kind: probe
    method: probe
    date: '2026-12-15T14:06:05+00:00'
    T_E_U:
    - [-0.9999615203135581, -0.004388602321828178, 0.007595924029289425, -0.0007851815288785912]
    - [0.004350143651901397, -0.9999776742445126, -0.005072204919316396, -0.0007185580354865202]
    - [0.007618014334832546, -0.005038966381765191, 0.9999582864676896, 0.18016090999244977]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {bead_rms_mm: 0.35404914997095266}
    residual_after: {bead_rms_mm: 0.05773972161403505}
    views:
      used: 13
      rejected: 3
      reasons: ['view 9: bead not seen in the sweep', 'view 8: an outlier (9.51 mm from its bead after
          the fit)', 'view 14: an outlier (3.41 mm from its bead after the fit)']
    extra:
      change_mm: 1.0764421532644268
      change_deg: 0.5801317220247463
      beads_b_m: [0.6799743423130068, -0.1600665403756507, 0.16321115105749207, 0.6799304776273575, -0.13010245817655144,
        0.12919262395623]
  guide:
    kind: guide
    method: guide
    date: '2026-12-15T16:51:06+00:00'
    guide: {slope_px_per_rad: 74.86681134037974, intercept_px: 20.356969376379656, offset_rad: -0.015125969551189914}
    residual_before: {rms_deg: 0.9000736960008467, rms_px: 0.40390542912142774}
    residual_after: {rms_deg: 0.24298791648145066, rms_px: 1.1198445426829036}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7574492138585431
      beta1_deg: -15.06019872202266
      fit_rms_px: 0.42074953308084223
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [59.48823011173692, 61.592921640968484, 62.26130691403756, 62.58996679678576, 64.87838363087351,
        65.81099877028385, 67.64140832811381, 68.56489307489274, 70.1660444589135, 70.88713025506027,
        73.11423712674629]
  time-offset:
    kind: time-offset
    method: time-offset
    date: '2026-12-15T14:04:20+00:00'
    time_offset_s: -0.050200999949625534
    residual_before: {rms_mm: 1.8196455076195368}
    residual_after: {rms_mm: 1.097354947914202}
    views:
      used: 60
      rejected: 0
      reasons: []
    extra: {latency_ms: 50.20099994962553, host_clock: 0.0}
