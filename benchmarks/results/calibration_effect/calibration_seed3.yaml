# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T14:09:47+00:00'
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
    date: '2026-12-15T14:09:47+00:00'
    guide: {slope_px_per_rad: 75.48828466726, intercept_px: 19.725665095727138, offset_rad: -0.011614886044095026}
    residual_before: {rms_deg: 0.7033808437940954, rms_px: 0.5627192715960444}
    residual_after: {rms_deg: 0.22776242865278223, rms_px: 0.7085274680700145}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7476483027811012
      beta1_deg: -14.224292564589051
      fit_rms_px: 0.5134310035445798
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [59.90617954699722, 61.204651048947945, 60.80090844563871, 62.77430543834631, 64.76083491753641,
        65.80882998424777, 66.96315044201364, 67.91034931491052, 70.07249201728962, 71.13991868661935,
        72.88555514913008]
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
