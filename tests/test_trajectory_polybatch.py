"""The batched outside-the-limits integral equals the scalar one, polynomial by polynomial."""

from __future__ import annotations

import numpy as np

from gcs_planner.trajectory.polybatch import outside_integrals
from gcs_planner.trajectory.reintegration import outside_integral


def test_outside_integrals_equal_the_scalar_ones() -> None:
    rng = np.random.default_rng(17)
    for n in range(1, 11):
        c = rng.normal(0.0, 1.5, (200, n))
        c[::7, 0] = 0.0        # a vanishing leading coefficient (np.roots trims it)
        c[3, -1] = 1.0         # the polynomial minus a bound has a zero constant term
        c[5] = 0.0
        c[5, -1] = 0.2         # inside the limits everywhere
        got = outside_integrals(c, -1.0, 1.0)
        want = np.array([outside_integral(row, -1.0, 1.0) for row in c])
        np.testing.assert_array_equal(got, want)
        assert got[5] == 0.0
    assert (got > 0).any()


def test_outside_integral_of_a_line_through_a_limit() -> None:
    # p(σ) = 3σ − 1 on [0, 1] is above 1 on (2/3, 1]: ∫ (3σ − 2) dσ over it = 1/6
    got = outside_integrals(np.array([[3.0, -1.0]]), -1.0, 1.0)
    np.testing.assert_allclose(got, [1.0 / 6.0], rtol=1e-12)
