"""The simulated world and connected arm the controller tests run on."""

from __future__ import annotations

from collections.abc import Iterator

from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig


def sim_rig(seed: int) -> Iterator[tuple[SimWorld, SimArm, BuildContext]]:
    """Yield a default world of ``seed``, its connected arm and the controller's build
    context; close both after (use as a fixture's body: ``yield from sim_rig(3)``)."""
    world = SimWorld(WorldConfig(), seed=seed)
    ctx = BuildContext(seed=seed, world=world)
    arm = SimArm(SimArmConfig(), ctx.for_slot("arm"))
    arm.connect()
    yield world, arm, ctx.for_slot("controller")
    arm.close()
    world.close()
