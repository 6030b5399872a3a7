"""``autobiopsy run PROFILE --record``: the raw device streams of a run, kept in its run folder.

The formats (:mod:`~autobiopsy.hardware.recording.formats`) are ones a lab already reads: the
ultrasound frames as a 3D Slicer volume sequence (``ultrasound.seq.nrrd``), the RGB-D
capture(s) as RealSense ``.db3`` recordings, the arm states as JSON lines. The observer that
writes them is :class:`~autobiopsy.hardware.recording.recorder.StreamRecorder`; the ``replay``
devices (``autobiopsy.hardware.replay``) play them back. See ``docs/recording.md``.
"""
