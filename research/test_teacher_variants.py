"""research/teacher_variants.py's bookkeeping (`python -m pytest research`; not part of the package's suite)."""

import numpy as np
import pytest


def test_teacher_variants_take_the_best_setting_of_each_scene():
    """Best of K over 4 scenes: a capture by any setting counts, a scene counts as collided only when every setting
    collided; the greedy picks take the setting with most new captures first; the drawn settings start with the
    package's and stay in their ranges, the default ones or those given."""
    from research import teacher_variants as tv
    from mjx_debris import planner

    success = np.array([[1, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 0]], bool)
    collided = np.array([[0, 0, 1, 1], [1, 1, 0, 1], [0, 1, 0, 0]], bool)
    assert tv.best_of(success, collided) == {"success": 0.75, "collision": 0.0, "timeout": 0.25}
    assert tv.best_of(success[1:], collided[1:])["collision"] == 0.25  # scene 1 (scene 3: row 2 timed out)
    assert tv.best_of(success[:2], collided[:2])["collision"] == 0.25  # scene 3: both rows collided
    assert tv.greedy_picks(success, 3)[:2] == [0, 1]
    settings = tv.draw_settings(50, seed=1)
    assert settings.shape == (50, len(tv.NAMES))
    assert list(settings[0]) == pytest.approx([planner.DETOUR[n] for n in tv.NAMES])
    narrowed = {**tv.RANGES, "gain": (4.0, 5.0)}  # --range gain 4 5
    for ranges, drawn in ((tv.RANGES, settings), (narrowed, tv.draw_settings(50, seed=1, ranges=narrowed))):
        for j, name in enumerate(tv.NAMES):
            low, high = ranges[name]
            assert np.all((drawn[1:, j] >= low * (1 - 1e-6)) & (drawn[1:, j] <= high * (1 + 1e-6))), name
