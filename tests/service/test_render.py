"""The activity encodings, against what pydantic makes of the ``Activity`` model."""

from __future__ import annotations

import numpy as np
import pytest

from service.render import activity_json
from service.schemas import Activity


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (40, 7)])
def test_activity_json_is_the_model_dump(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    a = np.log(rng.random(shape)) * rng.choice([1e-7, 1.0, 1e6, 1e300], size=shape)
    a[rng.random(shape) < 0.3] = -np.inf
    a.flat[-1] = -0.0
    if a.size > 3:
        a.flat[:3] = [np.nan, np.inf, -np.inf]
    rows = [[float(v) if np.isfinite(v) else None for v in row] for row in a]
    model = Activity(encoding="log", width=shape[1], height=shape[0], iteration=9, data=rows)
    assert activity_json(a, 9) == model.model_dump_json().encode()
