"""Both contact laws on one impact (cosim.plant.contact_laws): where MuJoCo agrees with the native spring.

At the MuJoCo plant's default impedance d = 1e-4 the impact of the paper's link 2 on a stiff,
damped circle (K_c 5000 N/m, D_c 5 N s/m) has the native plant's peak force to 3 % and depth
to 5 % (the bound of mujoco.c's contact_solref, R / (A + R), and the links' 0.1 mm capsule
radius), and the same duration to 2 ms; at d = 0.9 MuJoCo's soft constraint lets the link sink
far deeper with a fraction of the force: the mapping holds only for d / (1 - d) << 1.
"""

from __future__ import annotations

import pytest

from cosim.plant.contact_laws import compare

pytestmark = [pytest.mark.compiler]


def test_default_impedance_matches_the_native_spring_and_a_large_one_does_not():
    native, default, soft = compare(5000.0, 5.0, impedances=(1e-4, 0.9))
    assert native.peak_force > 1.0 and native.peak_depth > 5e-4  # a real impact
    assert default.peak_force == pytest.approx(native.peak_force, rel=3e-2)
    assert default.peak_depth == pytest.approx(native.peak_depth, rel=5e-2)
    assert abs(default.contact_time - native.contact_time) <= 2e-3
    assert soft.peak_force < 0.1 * native.peak_force and soft.peak_depth > 10 * native.peak_depth
