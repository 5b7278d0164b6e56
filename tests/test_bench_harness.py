"""The benchmark harness's Pinocchio models: a URDF chain rewritten with z joints only (the
form the C++ aba loop reads) has the same dynamics as Pinocchio's own model of the URDF."""
from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from benchmarks import harness, pycall  # noqa: E402

ROBOTS = ["erd:ur_description/urdf/ur5_robot.urdf", "erd:kinova_description/robots/kinova.urdf"]


@pytest.mark.parametrize("spec", ROBOTS)
def test_z_joint_rows_reproduce_the_urdf_dynamics(spec, rng):
    try:
        path = harness.resolve_path(spec)
    except harness.HarnessUnavailable as exc:
        pytest.skip(str(exc))
    urdf = pin.buildModelFromUrdf(path)
    urdf.armature = rng.uniform(0.0, 0.5, urdf.nv)
    rows = harness.pinocchio_rows(urdf)
    z = harness.model_from_rows(rows, urdf.gravity.linear)
    du, dz = urdf.createData(), z.createData()
    for _ in range(50):
        q, v, tau = (rng.uniform(-2.0, 2.0, urdf.nv) for _ in range(3))
        a = pin.aba(urdf, du, pycall.pinocchio_configuration(urdf, q), v, tau)
        b = pin.aba(z, dz, q, v, tau)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-11 * max(1.0, np.abs(a).max()))
    # the text file of the C++ loop carries the same rows
    lines = harness.pinocchio_description(urdf).splitlines()
    assert len(lines) == urdf.nv + 1 and len(lines[1].split()) == 1 + 9 + 3 + 1 + 3 + 9 + 1
