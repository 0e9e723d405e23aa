import math

import numpy as np
import pytest

from sb3_erppo.common.ambiguity import PAPER_ENTROPY_MAX, ambiguity_mask, locational_entropy


def test_binary_entropy_hand_values():
    p = np.array([0.0, 0.5, 1.0, 0.25, 0.1])
    h = locational_entropy(p)
    # H2(0.25) = -(0.25 log2 0.25 + 0.75 log2 0.75) = 0.5 + 0.311278 = 0.811278
    # H2(0.1)  = 0.1*3.321928 + 0.9*0.152003 = 0.468996
    np.testing.assert_allclose(h, [0.0, 1.0, 0.0, 0.8112781244591328, 0.4689955935892812], atol=1e-12)
    assert h.dtype == np.float64
    # symmetric
    np.testing.assert_allclose(locational_entropy(0.3), locational_entropy(0.7))


def test_paper_entropy_hand_values():
    p = np.array([0.0, 1.0, 0.5, math.exp(-1.0)])
    h = locational_entropy(p, kind="paper")
    np.testing.assert_allclose(h, [0.0, 0.0, 0.5 * math.log(2.0), math.exp(-1.0)], atol=1e-12)
    grid = np.linspace(0, 1, 10001)
    assert locational_entropy(grid, kind="paper").max() == pytest.approx(PAPER_ENTROPY_MAX, abs=1e-7)
    assert locational_entropy(grid).max() == pytest.approx(1.0)


def test_entropy_keeps_shape():
    p = np.random.default_rng(0).random((3, 4, 5))
    assert locational_entropy(p).shape == (3, 4, 5)
    assert np.all(locational_entropy(p) >= 0) and np.all(locational_entropy(p) <= 1)


def test_mask_hand_values():
    probs = np.array(
        [
            [0.0, 0.0, 0.0],  # nothing seen: H = 0
            [0.95, 0.0, 0.0],  # confident: H2(0.95) = 0.286
            [0.95, 0.5, 0.0],  # one ambiguous object: max H = 1
            [0.2, 0.0, 0.99],  # H2(0.2) = 0.7219
        ]
    )
    np.testing.assert_array_equal(ambiguity_mask(probs, 0.5), [0, 0, 1, 1])
    np.testing.assert_array_equal(ambiguity_mask(probs, 0.75), [0, 0, 1, 0])
    # sigma exactly at the entropy value counts as ambiguous (>=)
    np.testing.assert_array_equal(ambiguity_mask(np.array([[0.5]]), 1.0), [1])
    # paper kind: -0.5 ln 0.5 = 0.3466
    np.testing.assert_array_equal(ambiguity_mask(probs, 0.3, kind="paper"), [0, 0, 1, 1])
    np.testing.assert_array_equal(ambiguity_mask(probs, 0.35, kind="paper"), [0, 0, 0, 0])
    assert ambiguity_mask(probs, 0.5).dtype == np.int8


def test_mask_batch_axes_and_empty():
    probs = np.zeros((2, 3, 4))
    probs[1, 2, 3] = 0.4
    m = ambiguity_mask(probs, 0.5)
    assert m.shape == (2, 3)
    assert m.sum() == 1 and m[1, 2] == 1
    assert ambiguity_mask(np.zeros((5, 0)), 0.5).tolist() == [0] * 5


@pytest.mark.parametrize("bad", [[0.5, np.nan], [-0.1, 0.5], [1.0001]])
def test_entropy_bad_probabilities(bad):
    with pytest.raises(ValueError, match="p"):
        locational_entropy(np.array(bad))
    with pytest.raises(ValueError, match="p"):
        ambiguity_mask(np.array([bad]), 0.5)


@pytest.mark.parametrize("sigma", [-0.1, 1.5, float("nan")])
def test_mask_bad_threshold(sigma):
    with pytest.raises(ValueError, match="threshold"):
        ambiguity_mask(np.array([[0.5]]), sigma)


def test_bad_kind_and_scalar():
    with pytest.raises(ValueError, match="kind"):
        locational_entropy(0.5, kind="nats")
    with pytest.raises(ValueError, match="scalar"):
        ambiguity_mask(0.5, 0.5)
