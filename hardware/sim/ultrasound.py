"""The simulated ultrasound device: B-mode frames of the simulated world.

Each :meth:`SimUltrasound.frame` renders, with :class:`BModeSimulator`, what the probe sees
from its TRUE pose ``world.probe_pose_true()`` (flange · true ``T_E^U``, so the seeded probe
calibration error is in the image and not in the stamped pose): the world's phantom, deformed
by the contact model's displacement field, coupled where the face touches the skin, and the
physical needle when it is inserted (its bent shape in tissue, ``world.needle_polyline()``);
with a water bath in the world (``world.water_bath``) also the water: anechoic, coupling the
face where it is under the surface, the needle in it drawn straight (:meth:`_media`,
:mod:`~autobiopsy.hardware.sim.water_bath`). The frame's ``probe_pose`` is left None: the
engine stamps the NOMINAL pose from the arm, exactly as on the real rig.

**Latency** (``errors.ultrasound.latency_s`` = L): like a frame that reaches the host over a
PLUS/OpenIGTLink stream, a frame taken at simulated time t is stamped t (the time it arrives,
``timestamp``) but shows the probe where it truly was at t − L (the image content is L older
than its stamp), from the world's pose history (``world.probe_history``). The tissue's
deformation, the contact footprint and the needle are those of time t (they change slowly
while the probe moves; the latency is a property of the probe's motion). With L = 0 the frame
shows the probe where it is now.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.devices import Capability, UltrasoundSource
from autobiopsy.errors import DeviceError
from autobiopsy.hardware.sim.config import SimUltrasoundConfig
from autobiopsy.hardware.sim.ultrasound_model import BModeSimulator
from autobiopsy.hardware.sim.world import world_from_context
from autobiopsy.model import UltrasoundFrame

__all__ = ["SimUltrasound", "SimUltrasoundConfig", "make_ultrasound"]


class SimUltrasound(UltrasoundSource):
    """B-mode frames rendered from ``context.world`` (a ``SimWorld``)."""

    capabilities = frozenset({Capability.SIMULATED})

    def __init__(self, config: SimUltrasoundConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.config: SimUltrasoundConfig = config
        self._sim: BModeSimulator | None = None
        self._index = 0

    @property
    def world(self) -> Any:
        """The shared simulated world."""
        return self.context.world

    @property
    def simulator(self) -> BModeSimulator:
        """The image formation model (after ``connect()``)."""
        if self._sim is None:
            raise DeviceError("used before connect()", device=self.name)
        return self._sim

    def _connect(self) -> None:
        world = self.world
        if world is None:
            raise DeviceError("the simulated ultrasound needs a simulated world",
                              device=self.name)
        # One scatterer field per run: drawn once from the world's seeded stream.
        seed = int(world.rng("ultrasound").integers(0, 2**31 - 1))
        self._sim = BModeSimulator(
            probe=world.tool_true.probe, noise=world.errors.ultrasound, seed=seed,
            shape=self.config.shape_px, spacing_mm=self.config.spacing_mm,
            settings=self.config.imaging)
        self._index = 0

    def _close(self) -> None:
        self._sim = None

    def frame(self) -> UltrasoundFrame:
        """The frame at the world's current state (probe_pose None: the engine stamps it)."""
        self._require_connected()
        world = self.world
        contact = world.contact
        state = world.contact_state()
        pose = self._shown_pose(world)
        tissue, footprint, needle = self._media(world, pose)
        image = self.simulator.render(
            tissue, pose, displacement_fn=contact.displacement, footprint_fn=footprint,
            needle=needle,
            targets=[*world.phantom.lesions, *getattr(world, "calibration_spheres", ())],
            points=[b for b in getattr(world, "calibration_spheres", ()) if b.amplitude > 0])
        frame = UltrasoundFrame(image=image, spacing_mm=self.config.spacing_mm,
                                origin_px=(self.config.shape_px[1] / 2.0, 0.0),
                                timestamp=float(world.time_s),
                                in_contact=bool(state.in_contact), index=self._index)
        self._index += 1
        return frame

    @staticmethod
    def _media(world: Any, pose: np.ndarray) -> tuple[Any, Any, np.ndarray | None]:
        """The tissue function, the face's coupling and the needle polyline (B) to render
        for the probe at ``pose``: the phantom's, the contact model's footprint and the needle
        in tissue; with a water bath (``world.water_bath``) also the water (anechoic), the
        face's points under the water (coupled) and the needle in the water (straight: not in
        tissue, it does not bend), see :mod:`~autobiopsy.hardware.sim.water_bath`."""
        contact = world.contact
        needle = world.needle_polyline()
        bath = getattr(world, "water_bath", None)
        if bath is None:
            return world.phantom.tissue, contact.footprint_contact, needle
        radius = float(world.tool_true.probe.radius_m)

        def footprint(lateral_u: Any) -> Any:
            return contact.footprint_contact(lateral_u) | bath.face_wetted(pose, lateral_u,
                                                                           radius)

        if needle is None:
            needle = bath.needle_in_water(world.needle_curve())
        return bath.tissue_fn(world.phantom.tissue), footprint, needle

    @staticmethod
    def _shown_pose(world: Any) -> np.ndarray:
        """The true probe pose (4, 4) the frame shows: ``latency_s`` before now (see the
        module docstring)."""
        history = getattr(world, "probe_history", None)
        latency = float(world.errors.ultrasound.latency_s)
        if history is not None and latency > 0:
            past = history.at(float(world.time_s) - latency)
            if past is not None:
                return np.asarray(past, dtype=float)
        return np.asarray(world.probe_pose_true(), dtype=float)


def make_ultrasound(config: SimUltrasoundConfig, context: BuildContext) -> SimUltrasound:
    """Factory for the ``ultrasound``/``pybullet`` component; needs ``context.world``."""
    if context.world is None:
        world_from_context(context, "ultrasound.pybullet")  # raises the ConfigError
    return SimUltrasound(config, context)
