"""The activity encodings, against what pydantic makes of the ``Activity`` model."""

from __future__ import annotations

import numpy as np
import pytest

from service.render import activity_json_chunk, json_rows_per_chunk
from service.schemas import Activity


def _body(a: np.ndarray, iteration: int, step: int) -> bytes:
    h = a.shape[0]
    return b"".join(
        activity_json_chunk(a, iteration, y, min(h, y + step)) for y in range(0, h, step)
    )


def _landscape(shape: tuple[int, int]) -> np.ndarray:
    rng = np.random.default_rng(sum(shape))
    a = np.log(rng.random(shape)) * rng.choice([1e-7, 1.0, 1e6, 1e300], size=shape)
    a[rng.random(shape) < 0.3] = -np.inf
    a.flat[-1] = -0.0
    if a.size > 3:
        a.flat[:3] = [np.nan, np.inf, -np.inf]
    return a


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (40, 7), (120, 1000)])
def test_activity_json_is_the_model_dump(shape: tuple[int, int]) -> None:
    a = _landscape(shape)
    rows = [[float(v) if np.isfinite(v) else None for v in row] for row in a]
    model = Activity(encoding="log", width=shape[1], height=shape[0], iteration=9, data=rows)
    # in the pieces the service streams
    assert _body(a, 9, json_rows_per_chunk(shape[1])) == model.model_dump_json().encode()


@pytest.mark.parametrize("step", [1, 2, 3, 7, 40])
def test_any_split_into_pieces_joins_to_the_same_body(step: int) -> None:
    a = _landscape((40, 7))
    assert _body(a, 9, step) == _body(a, 9, 40)


def test_pieces_are_about_a_megabyte() -> None:
    assert json_rows_per_chunk(1) > 1000
    assert json_rows_per_chunk(2000) == 26
    assert json_rows_per_chunk(10**7) == 1
