"""``replay`` devices: a ``--record``ed run played back offline (``profiles/replay.yaml``).

One :class:`~autobiopsy.hardware.replay.session.ReplaySession` per recording holds its files
and a cursor (the capture or frame the run is at); the ``replay`` ultrasound, camera, arm and
needle driver share it. See ``docs/recording.md``.
"""
