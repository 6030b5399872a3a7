# autobiopsy calibration file (autobiopsy calibrate); metres, radians, seconds
date: '2026-12-15T16:49:41+00:00'
profile: /work/main/profiles/sim-calibration.yaml
results:
  hand-eye:
    kind: hand-eye
    method: hand-eye
    date: '2026-12-15T13:38:02+00:00'
    T_E_C:
    - [-0.999955978520239, -0.00937943331627609, 0.00025933047723959956, -0.0026740622546504713]
    - [0.009380303567276113, -0.9999495688253068, 0.0035874379532316193, -0.08883198251777946]
    - [0.00022566926384038472, 0.0035897126275051218, 0.9999935314973968, 0.06343086873352273]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {reprojection_rms_px: 2.5239647620795647, board_spread_mm: 1.4956509216641707}
    residual_after: {reprojection_rms_px: 0.1945375521123436, board_spread_mm: 0.15913202040563448}
    views:
      used: 12
      rejected: 0
      reasons: []
    extra:
      change_mm: 4.503968699622927
      change_deg: 0.5755930868071454
      board_origin_b_m: [0.39495633878222924, -0.3250377647058717, 0.0004968316515482509]
  probe:
    kind: probe
    method: probe
    date: '2026-12-15T13:43:07+00:00'
    T_E_U:
    - [-0.9999628446534686, 0.005874824588551055, -0.006308387162939761, -0.00036844008641372913]
    - [-0.005888107247460976, -0.9999804828384805, 0.002089051259019493, 0.0007426531164599053]
    - [-0.00629599123142534, 0.002126118099769937, 0.999977919814353, 0.17980666003725942]
    - [0.0, 0.0, 0.0, 1.0]
    residual_before: {bead_rms_mm: 0.3757535202763633}
    residual_after: {bead_rms_mm: 0.05389752224428307}
    views:
      used: 14
      rejected: 2
      reasons: ['view 8: an outlier (11.60 mm from its bead after the fit)', 'view 9: an outlier (11.76
          mm from its bead after the fit)']
    extra:
      change_mm: 0.8512708675014612
      change_deg: 0.5084599685616672
      beads_b_m: [0.6800953413399574, -0.16010258254447401, 0.16311320558467357, 0.6801294444259126, -0.1300601616054193,
        0.12911042838142675]
  guide:
    kind: guide
    method: guide
    date: '2026-12-15T16:49:40+00:00'
    guide: {slope_px_per_rad: 76.46516596163747, intercept_px: 18.69930580565315, offset_rad: -0.019347864436563153}
    residual_before: {rms_deg: 1.1323023713915896, rms_px: 0.9503894060863928}
    residual_after: {rms_deg: 0.23070196469678175, rms_px: 0.8988689403522885}
    views:
      used: 11
      rejected: 0
      reasons: []
    extra:
      beta0_deg_per_px: 0.7348607006007569
      beta1_deg: -13.066663489404714
      fit_rms_px: 0.5916927322324074
      angles_deg: [29.999999999999996, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0, 40.0]
      entry_px: [59.10285630039908, 61.00110004864255, 60.21586731425498, 62.27126033130361, 64.66129351000484,
        64.6290175177781, 66.99779500266925, 68.26647671842798, 69.13849228754268, 70.85972168878237,
        72.35751315145029]
  time-offset:
    kind: time-offset
    method: time-offset
    date: '2026-12-15T13:36:30+00:00'
    time_offset_s: -0.04999999999999988
    residual_before: {rms_mm: 1.7452767227367014}
    residual_after: {rms_mm: 0.09005317348253816}
    views:
      used: 60
      rejected: 0
      reasons: []
    extra: {latency_ms: 49.99999999999988}
