"""``scripts/diagnostics/path_length_probe.py``: its partial correlation against residuals of least-squares fits."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "diagnostics" / "path_length_probe.py"
_SPEC = importlib.util.spec_from_file_location("path_length_probe", _SCRIPT)
probe = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(probe)


def test_partial_correlation_is_that_of_the_residuals():
    rng = np.random.default_rng(3)
    z = rng.normal(size=4000)
    x = 0.8 * z + rng.normal(size=4000)
    y = 0.5 * z + 0.3 * x + rng.normal(size=4000)

    def residual(a):
        design = np.stack([z, np.ones_like(z)], axis=1)
        return a - design @ np.linalg.lstsq(design, a, rcond=None)[0]

    expected = np.corrcoef(residual(x), residual(y))[0, 1]
    r = np.corrcoef(np.stack([x, y, z]))
    assert probe.partial(r[0, 1], r[0, 2], r[1, 2]) == pytest.approx(expected, abs=1e-9)


def test_a_walk_set_by_the_word_count_alone_has_nothing_left_for_the_distance():
    rng = np.random.default_rng(0)
    geo = rng.uniform(4, 20, 5000)
    words = 2.0 * geo + rng.normal(0, 8, 5000)
    tl = 0.5 * words + rng.normal(0, 1, 5000)  # walks by the count, not by the route
    r_tg, r_tw, r_wg = np.corrcoef(tl, geo)[0, 1], np.corrcoef(tl, words)[0, 1], np.corrcoef(words, geo)[0, 1]
    assert abs(probe.partial(r_tg, r_tw, r_wg)) < 0.05 < probe.partial(r_tw, r_tg, r_wg)
