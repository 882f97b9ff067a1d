"""Cross-validated choice of the free set: folds, scores, the one-standard-error rule."""
import numpy as np
import pytest

from identification.problem import resolve_free
from identification.select import CANDIDATES, choose, fold_score, folds_for


def _row(name, n, mean, se, on_bound=None, failed=()):
    return {"name": name, "free": ["x"] * n, "mean": mean, "se": se,
            "on_bound": on_bound or {}, "failed": list(failed)}


def test_folds_cover_every_row_once_and_extrapolate_the_longest_third():
    t = np.arange(1, 16) / 10
    folds = folds_for(t, 3)
    rows = np.sort(np.concatenate([h for n, h in folds if n != "extrapolation"]))
    assert np.array_equal(rows, np.arange(15))
    ext = dict(folds)["extrapolation"]
    assert np.array_equal(ext, np.arange(10, 15))


def test_fold_score_is_rms_of_rmse_over_sigma():
    s = fold_score({"p1_final_kpa": 2.0, "p2_final_kpa": 0.0, "k2_final_percent": 0.2,
                    "theta_final_deg": 0.0})
    assert s == pytest.approx(np.sqrt((4 + 4) / 4))


def test_smaller_set_within_one_se_wins():
    rows = [_row("small", 2, 1.10, 0.2), _row("big", 8, 1.00, 0.15)]
    assert choose(rows)[0] == "small"
    rows = [_row("small", 2, 1.30, 0.2), _row("big", 8, 1.00, 0.15)]
    assert choose(rows)[0] == "big"


def test_a_bound_or_a_failed_fold_is_not_admissible():
    rows = [_row("small", 2, 0.5, 0.1, on_bound={"f": ["force_scale"]}),
            _row("mid", 4, 0.6, 0.1, failed=["extrapolation"]), _row("big", 8, 2.0, 0.1)]
    assert choose(rows)[0] == "big"
    assert choose(rows[:2])[0] is None


def test_scale_mode_frees_only_the_force_scale():
    free = resolve_free(CANDIDATES["valve+spring"], "scale")
    assert "force_scale" in free and "force_scale_per_mpa" not in free
    assert "force_scale" not in resolve_free(["force_scale", "K_S_N"], "none")
