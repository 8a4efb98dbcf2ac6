"""The true contact distance of the summary evaluated at the rows it is judged on only (cosim.summary): the
same values as at every row, and those of the planar arm's closed-form kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.scenario import load_scenario
from cosim.summary import true_contact_distance


@pytest.fixture(scope="module")
def columns():
    robot = load_scenario("paper").robot
    rng = np.random.default_rng(3)
    rows = 500
    data = {"state.q": rng.uniform(-np.pi, np.pi, (rows, robot.n)),
            "contact.link": rng.integers(0, robot.n + 1, rows).astype(float),
            "contact.x": rng.uniform(-1, 1, rows), "contact.y": rng.uniform(-1, 1, rows)}
    return robot, data


def test_distance_at_chosen_rows_is_that_at_every_row_and_the_closed_form(columns):
    robot, data = columns
    use = (data["contact.link"] > 0) & (data["state.q"][:, 0] > -1.0)
    at_rows = true_contact_distance(robot, data, use)
    assert at_rows.shape == (use.sum(),)
    np.testing.assert_array_equal(at_rows, true_contact_distance(robot, data)[use])
    lengths = np.array([link.l for link in robot.links])
    angles = np.cumsum(data["state.q"][use], axis=1)  # absolute link angles of a planar chain (relative joints)
    steps = lengths[None, :, None] * np.stack([np.sin(angles), -np.cos(angles)], axis=2)  # q = 0 hangs down
    joints = np.concatenate([np.zeros((use.sum(), 1, 2)), np.cumsum(steps, axis=1)], axis=1)  # base first
    link = data["contact.link"][use].astype(int)
    base = joints[np.arange(link.size), link - 1]
    point = np.stack([data["contact.x"][use], data["contact.y"][use]], axis=1)
    np.testing.assert_allclose(at_rows, np.linalg.norm(point - base, axis=1), rtol=1e-12, atol=1e-12)
