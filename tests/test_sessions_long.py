"""Long sessions (issue 15): circumduction turns at full range, sessions assembled from their
distinct pieces, bounded memory, compact files.

Expected values are typed from the item's numbers (math.radians here) and MODEL.md's sign
conventions (right foot: inversion alpha > 0, plantarflexion beta > 0), never taken from
prs3opt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from prs3opt.exercise import PlanningExercise
from prs3opt.session import SessionItem, movement_reference


# ---------------------------------------------------------------------- circumduction turns
@pytest.mark.parametrize("turns", [1, 2])
def test_circumduction_turns_reach_the_prescribed_range(turns: int) -> None:
    item = SessionItem(movement="circumduction", dorsiflexion=math.radians(8),
                       plantarflexion=math.radians(12), inversion=math.radians(8),
                       eversion=math.radians(5), speed=math.radians(20), turns=turns)
    ref = PlanningExercise(reference=movement_reference(item, "right")).build_reference()
    t = np.linspace(0.0, ref.duration, 400001)
    q = ref.evaluate(t)[0]
    alpha, beta = q[:, 1], q[:, 2]
    assert alpha.max() == pytest.approx(math.radians(8), abs=1e-7)    # inversion
    assert -alpha.min() == pytest.approx(math.radians(5), abs=1e-7)   # eversion
    assert beta.max() == pytest.approx(math.radians(12), abs=1e-7)    # plantarflexion
    assert -beta.min() == pytest.approx(math.radians(8), abs=1e-7)    # dorsiflexion
    # the full range is held for `turns` whole turns: the time spent within 1e-9 of the
    # ellipse's full size is turns periods
    ca, cb = math.radians(1.5), math.radians(2.0)
    sa, sb = math.radians(6.5), math.radians(10.0)
    r = np.hypot((alpha - ca) / sa, (beta - cb) / sb)
    period = 2 * math.pi * sb / math.radians(20)
    full = (np.abs(r - 1.0) < 1e-9).sum() * (t[1] - t[0])
    assert full == pytest.approx(turns * period, rel=2e-3)
