import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_erppo.dsa import LEGACY_FEATURE_NAMES, DetectionDataset, DSALearner, records_from_infos, roc_auc

WEATHER = {"fog": 0.1, "rain": 0.5, "wave_length": 1000.0, "wave_amplitude": 20.0}


def synthetic_dataset(n=4000, seed=0, k=3):
    """Labels from a known logistic in altitude, fog and a wiggle in x: learnable, not linear."""
    rng = np.random.default_rng(seed)
    f = np.column_stack(
        [
            rng.uniform(0, 500, n),
            rng.uniform(0, 500, n),
            rng.uniform(0, 500, n),
            rng.integers(0, 200, n),
            rng.uniform(0, 1, n),
            rng.uniform(0, 0.3, n),
            rng.uniform(521, 6000, n),
            rng.uniform(4, 80, n),
        ]
    )
    logit = f[:, 2] / 50 - 5 + f[:, 5] * 20 - 3 + 2 * np.sin(f[:, 0] / 40)
    p = 1 / (1 + np.exp(-logit))
    labels = (rng.random(n) < p).astype(np.int8)
    conf = rng.random((n, k)).astype(np.float32)
    meta = {"sigma": 0.5, "entropy_kind": "binary", "area_size": 500.0, "max_altitude": 500.0, "detector": "synthetic"}
    return DetectionDataset(f, conf, labels, meta)


# ---------------------------------------------------------------------------------------------------- roc auc
def test_roc_auc_hand_values():
    assert roc_auc([0, 0, 1, 1], [0.1, 0.2, 0.3, 0.4]) == 1.0
    assert roc_auc([1, 1, 0, 0], [0.1, 0.2, 0.3, 0.4]) == 0.0
    assert roc_auc([0, 1, 0, 1], [0.5, 0.5, 0.5, 0.5]) == 0.5  # ties -> average rank
    # pairs (pos, neg): (0.4 vs 0.1) win, (0.4 vs 0.4) tie, (0.35 vs 0.1) win, (0.35 vs 0.4) loss -> 2.5/4
    assert roc_auc([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.4]) == pytest.approx(0.625)
    assert np.isnan(roc_auc([1, 1], [0.2, 0.3]))


def test_roc_auc_matches_pairwise_count():
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 300)
    s = rng.integers(0, 10, 300).astype(float)  # many ties
    pos, neg = s[y == 1], s[y == 0]
    pairwise = ((pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()) / (pos.size * neg.size)
    assert roc_auc(y, s) == pytest.approx(pairwise)


# ---------------------------------------------------------------------------------------------------- dataset
def test_dataset_split_and_concatenate():
    ds = synthetic_dataset(1000)
    train, val = ds.split(0.2, seed=3)
    assert len(train) == 800 and len(val) == 200
    both = DetectionDataset.concatenate([train, val])
    assert sorted(map(tuple, both.features.tolist())) == sorted(map(tuple, ds.features.tolist()))
    _t2, v2 = ds.split(0.2, seed=3)
    np.testing.assert_array_equal(v2.features, val.features)
    with pytest.raises(ValueError, match="val_fraction"):
        ds.split(1.0)


def test_dataset_save_load_roundtrip(tmp_path):
    ds = synthetic_dataset(500)
    path = tmp_path / "survey.npz"
    ds.save(path)
    back = DetectionDataset.load(path)
    np.testing.assert_array_equal(back.features, ds.features)
    np.testing.assert_array_equal(back.confidences, ds.confidences)
    np.testing.assert_array_equal(back.labels, ds.labels)
    assert back.metadata == ds.metadata and back.metadata["time_unit"] == "step"
    assert [p for p in os.listdir(tmp_path) if p.endswith(".tmp")] == []
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def _write_npz(path, header, **arrays):
    header_bytes = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(path, header=header_bytes, **arrays)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda h, a: h.update(schema="something.else"), "schema"),
        (lambda h, a: h.update(version=99), "version"),
        (lambda h, a: h.update(feature_names=["x", "y"]), "feature_names"),
        (lambda h, a: a.pop("labels"), "labels"),
        (lambda h, a: a.update(features=a["features"][:, :5]), "features"),
        (lambda h, a: a["features"].__setitem__((3, 5), np.nan), "NaN.*fog"),
        (lambda h, a: a["features"].__setitem__((3, 2), -1.0), "'z'"),
        (lambda h, a: a["confidences"].__setitem__((0, 0), 1.5), "confidences"),
        (lambda h, a: a["labels"].__setitem__(0, 2), "labels"),
        (lambda h, a: h.update(n_records=7), "n_records"),
        (lambda h, a: h["metadata"].update(feature_bounds={"x": [0, 100]}), "'x' out of range"),
        (lambda h, a: h["metadata"].update(sigma=3.0), "sigma"),
    ],
)
def test_dataset_load_rejects_bad_files(tmp_path, mutate, match):
    ds = synthetic_dataset(50)
    header = ds._header()
    header["metadata"] = dict(header["metadata"])
    arrays = {"features": ds.features.copy(), "confidences": ds.confidences.copy(), "labels": ds.labels.copy()}
    mutate(header, arrays)
    path = tmp_path / "bad.npz"
    _write_npz(path, header, **arrays)
    with pytest.raises(ValueError, match=match):
        DetectionDataset.load(path)


def test_dataset_load_rejects_garbage(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match=r"garbage\.npz"):
        DetectionDataset.load(path)
    np.savez(tmp_path / "noheader.npz", features=np.zeros((2, 8)))
    with pytest.raises(ValueError, match="header"):
        DetectionDataset.load(tmp_path / "noheader.npz")


def test_dataset_constructor_validates():
    with pytest.raises(ValueError, match="features"):
        DetectionDataset(np.zeros((3, 7)), np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(ValueError, match="labels"):
        DetectionDataset(np.zeros((3, 8)), np.zeros((3, 1)), np.zeros(4))
    with pytest.raises(ValueError, match="labels"):
        DetectionDataset(np.zeros((3, 8)), np.zeros((3, 1)), np.array([0.0, np.nan, 1.0]))


def test_failed_dataset_save_keeps_good_file(tmp_path, monkeypatch):
    ds = synthetic_dataset(100)
    path = tmp_path / "survey.npz"
    ds.save(path)
    good = path.read_bytes()

    def failing_fsync(fd):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="disk full"):
        synthetic_dataset(200, seed=5).save(path)
    monkeypatch.undo()
    assert path.read_bytes() == good
    assert os.listdir(tmp_path) == ["survey.npz"]  # no temp file left behind
    assert len(DetectionDataset.load(path)) == 100


# ---------------------------------------------------------------------------------------------------- learner
@pytest.fixture(scope="module")
def fitted():
    ds = synthetic_dataset(6000)
    learner = DSALearner(hidden_sizes=(64, 64))
    history = learner.fit(ds, epochs=8, batch_size=256, lr=3e-3, val_fraction=0.2)
    return ds, learner, history


def test_learner_beats_constant_predictor(fitted):
    ds, learner, history = fitted
    assert set(history) >= {"train_loss", "val_loss", "val_auc"}
    assert len(history["val_auc"]) == 8
    _, val = ds.split(0.2, seed=0)
    constant_brier = float(np.mean((val.labels - ds.split(0.2, seed=0)[0].labels.mean()) ** 2))
    assert history["val_loss"][-1] < 0.8 * constant_brier
    assert history["val_auc"][-1] > 0.85
    assert history["train_loss"][-1] < history["train_loss"][0]
    pred = learner.predict(val.features)
    assert pred.shape == (len(val),) and pred.dtype == np.float32
    assert pred.min() >= 0 and pred.max() <= 1


def test_learner_loss_is_the_papers(monkeypatch):
    """train_loss = mean squared error + lambda/2 * sum of squared parameters (checked on one full batch, lr ~ 0)."""
    ds = synthetic_dataset(64)
    learner = DSALearner(hidden_sizes=(4,))
    lam = 0.3
    history = learner.fit(ds, epochs=1, batch_size=64, weight_decay=lam, val_fraction=0.0, lr=1e-12)
    x = torch.as_tensor((ds.features - learner.input_mean) / learner.input_std)
    with torch.no_grad():
        mse = torch.mean((learner.net(x).squeeze(-1) - torch.as_tensor(ds.labels, dtype=torch.float32)) ** 2)
        penalty = 0.5 * lam * sum(float((p * p).sum()) for p in learner.net.parameters())
    assert history["train_loss"][0] == pytest.approx(float(mse) + penalty, rel=1e-4)
    assert history["train_mse"][0] == pytest.approx(float(mse), rel=1e-4)


def test_learner_deterministic():
    ds = synthetic_dataset(500)
    a, b = DSALearner(hidden_sizes=(8,)), DSALearner(hidden_sizes=(8,))
    a.fit(ds, epochs=2, seed=1)
    b.fit(ds, epochs=2, seed=1)
    np.testing.assert_array_equal(a.parameters_vector(), b.parameters_vector())


def test_logistic_baseline_is_linear():
    learner = DSALearner(hidden_sizes=())
    learner.fit(synthetic_dataset(200), epochs=1)
    assert len(learner.net) == 2 and isinstance(learner.net[0], torch.nn.Linear)


def test_predict_bad_input(fitted):
    _, learner, _ = fitted
    with pytest.raises(ValueError, match=r"\(N, 8\)"):
        learner.predict(np.zeros((3, 7)))
    with pytest.raises(ValueError, match="NaN"):
        learner.predict(np.full((1, 8), np.nan))
    with pytest.raises(RuntimeError, match="not fitted"):
        DSALearner().predict(np.zeros((1, 8)))
    assert learner.predict(np.zeros(8, np.float32)).shape == (1,)


def test_predict_map_matches_predict(fitted):
    _, learner, _ = fitted
    m = learner.predict_map(50.0, t=10, weather=WEATHER)
    assert m.shape == (10, 10, 10) and m.dtype == np.float32
    xs, ys, zs = learner.map_axes(50.0)
    assert xs[0] == 25.0 and zs[-1] == 475.0
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    weather = [WEATHER[k] for k in LEGACY_FEATURE_NAMES[4:]]  # the fixture's learner has the 0.1 columns
    feats = np.column_stack([grid, np.full((len(grid), 1), 10.0), np.tile(weather, (len(grid), 1))])
    np.testing.assert_allclose(learner.predict(feats).reshape(m.shape), m, atol=2e-6)
    # small chunks give the same map
    np.testing.assert_allclose(learner.predict_map(50.0, t=10, weather=WEATHER, chunk_points=7), m, atol=1e-6)
    # the bfloat16 path is close, and num_threads is restored
    threads = torch.get_num_threads()
    fast = learner.predict_map(50.0, t=10, weather=WEATHER, precision="bfloat16", num_threads=1)
    assert fast.dtype == np.float32 and np.abs(fast - m).max() < 0.05
    assert torch.get_num_threads() == threads


def test_predict_map_bad_input(fitted):
    _, learner, _ = fitted
    with pytest.raises(ValueError, match="does not divide"):
        learner.predict_map(3.0, t=0, weather=WEATHER)
    with pytest.raises(ValueError, match="resolution"):
        learner.predict_map(-1.0, t=0, weather=WEATHER)
    with pytest.raises(ValueError, match="wave_amplitude"):
        learner.predict_map(50.0, t=0, weather={"fog": 0, "rain": 0, "wave_length": 600})
    with pytest.raises(ValueError, match="t "):
        learner.predict_map(50.0, t=float("nan"), weather=WEATHER)
    with pytest.raises(ValueError, match="precision"):
        learner.predict_map(50.0, t=0, weather=WEATHER, precision="float16")


def test_fit_bad_input():
    ds = synthetic_dataset(50)
    with pytest.raises(ValueError, match="epochs"):
        DSALearner().fit(ds, epochs=0)
    with pytest.raises(ValueError, match="weight_decay"):
        DSALearner().fit(ds, weight_decay=-1.0)
    with pytest.raises(ValueError, match="DetectionDataset"):
        DSALearner().fit(np.zeros((5, 8)))
    with pytest.raises(ValueError, match="hidden_sizes"):
        DSALearner(hidden_sizes=(0,))


def test_learner_save_load_roundtrip(tmp_path, fitted):
    ds, learner, _ = fitted
    path = tmp_path / "dsa.pt"
    learner.save(path)
    back = DSALearner.load(path)
    np.testing.assert_array_equal(back.predict(ds.features[:100]), learner.predict(ds.features[:100]))
    assert back.metadata == learner.metadata and back.history == learner.history and back.n_fits == learner.n_fits
    # unfitted learners round-trip too
    DSALearner(hidden_sizes=(3, 2)).save(tmp_path / "empty.pt")
    empty = DSALearner.load(tmp_path / "empty.pt")
    assert not empty.is_fitted and empty.hidden_sizes == (3, 2)


def test_learner_load_rejects_bad_files(tmp_path, fitted):
    _, learner, _ = fitted
    (tmp_path / "junk.pt").write_bytes(b"\x00junk")
    with pytest.raises(ValueError, match=r"junk\.pt"):
        DSALearner.load(tmp_path / "junk.pt")
    torch.save({"schema": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="schema"):
        DSALearner.load(tmp_path / "other.pt")
    learner.save(tmp_path / "good.pt")
    payload = torch.load(tmp_path / "good.pt", weights_only=True)
    payload["version"] = 42
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="version"):
        DSALearner.load(tmp_path / "future.pt")
    data = (tmp_path / "good.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"truncated\.pt"):
        DSALearner.load(tmp_path / "truncated.pt")


def test_failed_learner_save_keeps_good_file(tmp_path, fitted, monkeypatch):
    _, learner, _ = fitted
    path = tmp_path / "dsa.pt"
    learner.save(path)
    good = path.read_bytes()

    def failing_save(*args, **kwargs):
        raise RuntimeError("simulated crash while writing")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(RuntimeError, match="simulated"):
        learner.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == good and os.listdir(tmp_path) == ["dsa.pt"]


def test_refit_continues_and_keeps_normalization(fitted):
    ds = synthetic_dataset(300, seed=9)
    learner = DSALearner(hidden_sizes=(8,))
    learner.fit(ds, epochs=1)
    mean = learner.input_mean.copy()
    before = learner.parameters_vector()
    learner.fit(synthetic_dataset(300, seed=10), epochs=1)
    np.testing.assert_array_equal(learner.input_mean, mean)
    assert not np.array_equal(before, learner.parameters_vector())
    assert learner.n_fits == 2 and len(learner.history["val_auc"]) == 2


# ---------------------------------------------------------------------------------------------------- records
def fake_info(pose, step, locational, detections):
    return {
        "pose": np.asarray(pose, dtype=np.float64),
        "step": step,
        "weather": dict(WEATHER),
        "locational_probabilities": np.asarray(locational, dtype=np.float32),
        "detections": np.asarray(detections, dtype=np.float32),
        "n_false_positives": 0,
    }


def test_records_from_infos():
    empty = np.zeros((2, 7), np.float32)
    empty[:, 6] = -1
    fp = empty.copy()
    fp[0] = [0, 0.3, 10, 10, 4, 4, -1]  # a false positive, H2(0.3) = 0.881
    seen = empty.copy()
    seen[0] = [1, 0.97, 50, 50, 9, 9, 2]  # true object 2, already in the locational probabilities
    infos = [
        fake_info([1, 2, 30], 5, [0, 0, 0], empty),
        fake_info([3, 4, 40], 6, [0, 0, 0], fp),
        fake_info([5, 6, 50], 7, [0, 0.45, 0.97], seen),
        fake_info([7, 8, 60], 8, [0, 0, 0.97], seen),
        fake_info([9, 9, 70], 9, [0, 0, 0], seen * np.array([1, 0.4, 1, 1, 1, 1, 1], np.float32)),  # confused
    ]
    features, confidences, labels = records_from_infos(infos, sigma=0.5)
    assert features.shape == (5, 8) and confidences.shape == (5, 5)
    np.testing.assert_allclose(features[1], [3, 4, 40, 6, 0.5, 0.1, 1000, 20], rtol=1e-6)
    np.testing.assert_allclose(confidences[1], [0, 0, 0, 0.3, 0])
    np.testing.assert_allclose(confidences[3], [0, 0, 0.97, 0, 0])
    np.testing.assert_allclose(confidences[4], [0, 0, 0, 0.388, 0], rtol=1e-5)  # 0.97 * 0.4, a confusion
    np.testing.assert_array_equal(labels, [0, 1, 1, 0, 1])
    with pytest.raises(ValueError, match="lacks"):
        records_from_infos([{"pose": np.zeros(3)}])
    assert records_from_infos([{"pose": np.zeros(3)}, *infos], skip_incomplete=True)[0].shape == (5, 8)


# ---------------------------------------------------------------------------------------------------- survey
maritime_env = pytest.importorskip("maritime_env")
from sb3_erppo.common.ambiguity import ambiguity_mask  # noqa: E402
from sb3_erppo.dsa import survey  # noqa: E402


def test_survey_deterministic_and_well_formed():
    # the paper's survey: one fixed scene, every frame labelled with the entropy mask
    a = survey(3000, seed=7, n_envs=8, label="entropy", scene="fixed")
    b = survey(3000, seed=7, n_envs=8, label="entropy", scene="fixed")
    c = survey(3000, seed=8, n_envs=8, label="entropy", scene="fixed")
    assert len(a) == 3000 and a.features.shape == (3000, 12) and a.confidences.shape == (3000, 3 + 8)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.confidences, b.confidences)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert not np.array_equal(a.features, c.features)
    meta = a.metadata
    assert meta["detector"] == "analytic" and meta["sigma"] == 0.8 and meta["time_unit"] == "step"
    assert np.asarray(meta["object_positions"]).shape == (3, 2)
    # labels are the ambiguity mask of the stored confidences
    np.testing.assert_array_equal(a.labels, ambiguity_mask(a.confidences, 0.8))
    # t covers the episode, altitudes the band, the scene is seen often enough to be informative
    t = a.features[:, 3]
    assert t.min() == 0 and t.max() >= 100
    z = a.features[:, 2]
    assert z.min() >= 10.0 and z.max() <= 500.0
    assert 0.02 < a.labels.mean() < 0.6
    assert (a.confidences[:, :3].max(axis=1) > 0).mean() > 0.1


def test_survey_poses_and_weather_options():
    poses = np.array([[100.0, 120.0, 30.0], [400.0, 50.0, 300.0]])
    ds = survey(6, seed=0, poses=poses, weather={"fog": 0.25, "rain": 0.0}, max_steps=5, n_uavs=2, label="entropy")
    np.testing.assert_allclose(ds.features[:, :3], np.resize(poses, (6, 3)), atol=1e-3)
    np.testing.assert_allclose(ds.features[:, 5], 0.25, atol=1e-6)  # fog column
    np.testing.assert_allclose(ds.features[:, 4], 0.0)
    assert ds.features[:, 3].tolist() == [0, 0, 1, 1, 2, 2]  # one env with 2 UAVs: two frames per step


def test_survey_grid_mode_covers_cells():
    ds = survey(None, mode="grid", resolution=125.0, seed=0, label="entropy")
    # 4 x 4 cells horizontally; altitude centres 62.5 … 437.5 all inside the band [10, 500]
    assert len(ds) == 4 * 4 * 4
    cells = {tuple(r) for r in ds.features[:, :3].round(3).tolist()}
    assert len(cells) == 64 and (62.5, 62.5, 62.5) in cells
    assert ds.metadata["mode"] == "grid" and ds.metadata["resolution"] == 125.0


def test_survey_bad_input():
    with pytest.raises(ValueError, match="detector"):
        survey(10, detector="yolo")
    with pytest.raises(ValueError, match="mode"):
        survey(10, mode="spiral")
    with pytest.raises(ValueError, match="does not divide"):
        survey(None, mode="grid", resolution=3.0)
    with pytest.raises(ValueError, match="max_speed"):
        survey(10, max_speed=5.0)
    with pytest.raises(ValueError, match="n_samples"):
        survey(0)
    with pytest.raises(ValueError, match="object_positions"):
        survey(10, object_positions=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="n_uav"):
        survey(10, n_uavs=0)


def test_survey_missed_in_view_adds_failures():
    plain = survey(2000, seed=3, label="entropy")
    missed = survey(2000, seed=3, label="entropy", missed_in_view=True)
    np.testing.assert_array_equal(plain.features, missed.features)
    assert np.all(missed.labels >= plain.labels) and missed.labels.sum() > plain.labels.sum()


def test_learner_on_small_survey_beats_constant():
    ds = survey(8000, seed=0, n_envs=16)
    train, test = ds.split(0.25, seed=1)
    learner = DSALearner(hidden_sizes=(64, 64))
    learner.fit(train, epochs=10, batch_size=256, lr=3e-3, val_fraction=0.0)
    pred = learner.predict(test.features)
    constant = float(train.labels.mean())
    assert roc_auc(test.labels, pred) > 0.8
    assert np.mean((pred - test.labels) ** 2) < np.mean((constant - test.labels) ** 2)


def test_plots_write_png(tmp_path, fitted):
    from sb3_erppo.dsa.plotting import ambiguity_slices, plot_ambiguity_map, plot_training_history

    _, learner, history = fitted
    values, xs, _ = ambiguity_slices(learner, [20.0, 200.0], WEATHER, resolution=50.0)
    assert xs[0] == 25.0
    assert values.shape == (2, 10, 10) and values.min() >= 0 and values.max() <= 1
    path = plot_ambiguity_map(learner, tmp_path / "map.png", altitudes=(20.0, 200.0), resolution=50.0,
                              object_positions=np.array([[100.0, 100.0]]))
    assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Path(plot_training_history(history, tmp_path / "fit.png")).read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="fog"):
        ambiguity_slices(learner, [20.0], {"rain": 0.0, "wave_length": 600.0, "wave_amplitude": 4.0})


# ------------------------------------------------------------------------------------ M̂ moves the right way
COMMITTED_LEARNER = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "dsa_learner_paper.pt"


CALM = {"fog": 0.0, "rain": 0.0, "wave_length": 3000.0, "wave_amplitude": 10.0}


def _check_directions(learner):
    """Each factor's direction as partial dependence over held-out looks made near the altitude in question
    (``benchmarks/dsa_quality.py`` reports the whole sweeps and the survey's own rates): from a calm sea, each of
    fog, rain and waves raises M̂; so does altitude; and in the weather rows
    of ``plot_ambiguity_map`` clear weather is below the other two, and the storm above moderate weather at 100 m.
    (Below 50 m the survey's own rates of moderate weather and the storm are equal, about 0.67: persons cannot be
    confirmed in either, ships in both.)"""
    from sb3_erppo.dsa.plotting import DEFAULT_WEATHERS

    probe = survey(10_000, preset="paper", seed=11).features
    z = probe[:, 2]

    def pd(altitude, **weather):
        near = probe[np.abs(np.log(z / altitude)) < np.log(1.3)]
        return learner.partial_dependence(near, **weather)

    # each factor where the survey's own rate moves most: fog at 30 m (0.61 -> 0.68), rain and waves at 15 m
    for factor, worst, altitude in (("fog", 0.3, 30.0), ("rain", 1.0, 15.0), ("wave_amplitude", 80.0, 15.0)):
        assert pd(altitude, **{**CALM, factor: worst}) > pd(altitude, **CALM) + 0.02, factor
    assert pd(200.0, **CALM) > pd(15.0, **CALM) + 0.3  # altitude
    rows = {altitude: [pd(altitude, **{k: v for k, v in w.items() if k != "sun_elevation"})
                       for w in DEFAULT_WEATHERS.values()] for altitude in (20.0, 100.0)}
    for altitude, (clear, moderate, storm) in rows.items():
        assert clear < moderate and clear < storm, (altitude, rows)
    assert rows[100.0][2] > rows[100.0][1], rows


def test_the_committed_learner_rises_with_each_factor():
    """The learner `python benchmarks/dsa_quality.py` fits with the defaults (new scenes, label 'unconfirmed')."""
    learner = DSALearner.load(COMMITTED_LEARNER)
    assert learner.feature_names[-4:] == ("sun_elevation", "log_pixels_on_person", "optical_depth", "datum_distance")
    assert learner.metadata["scene"] == "random" and learner.metadata["label"] == "unconfirmed"
    _check_directions(learner)


@pytest.mark.slow
def test_a_fresh_default_learner_rises_with_each_factor():
    learner = DSALearner()
    learner.fit(survey(100_000, seed=0))
    _check_directions(learner)


def test_default_survey_labels_what_went_unconfirmed():
    ds = survey(3000, seed=4, n_envs=8)
    meta = ds.metadata
    assert meta["scene"] == "random" and meta["label"] == "unconfirmed" and meta["confirm_threshold"] == 0.7
    # every record saw a true object; the label is "one of them stayed below the confirmation threshold"
    n_objects = 3
    locational = ds.confidences[:, :n_objects]
    assert np.all(ds.labels[locational.max(axis=1) < 0.7] == 1)  # nothing confirmed: an object in view failed
    assert np.all(locational[ds.labels == 0].max(axis=1) >= 0.7)  # a clear frame confirmed what it saw
    assert 0.05 < ds.labels.mean() < 0.99  # both outcomes occur
    assert 0.5 < meta["label_agreement"]["detections_agrees_with_unconfirmed"] <= 1.0
    with pytest.raises(ValueError, match=r"label='guess': allowed"):
        survey(10, label="guess")
    with pytest.raises(ValueError, match="target_classes"):
        survey(10, target_classes=(2,))


def test_the_datum_distance_column_and_the_map_of_a_learner_that_reads_it():
    """``datum_distance`` is the horizontal distance from the look to the search datum the env infos report, and
    ``predict_map`` (which folds the first layer per axis) gives what ``predict`` gives at every cell."""
    from sb3_erppo.dsa import survey
    from sb3_erppo.dsa.features import compute_features

    data = survey(600, preset="easy", seed=3, n_envs=4)
    assert data.feature_names[-1] == "datum_distance"
    d = data.features[:, -1]
    assert d.min() >= 0 and d.max() <= np.hypot(*[data.metadata["area_size"]] * 2)
    learner = DSALearner(hidden_sizes=(8,), seed=0)
    learner.fit(data, epochs=1)
    weather = {**WEATHER, "sun_elevation": 40.0}
    datum = (120.0, 310.0)
    m = learner.predict_map(40.0, t=5, weather=weather, datum=datum)
    xs, ys, zs = learner.map_axes(40.0)
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    feats = compute_features(grid, np.full(len(grid), 5.0), np.tile([weather[k] for k in ("rain", "fog", "wave_length",
                             "wave_amplitude")], (len(grid), 1)), learner.metadata["feature_context"],
                             np.full(len(grid), 40.0), learner.feature_names, datum=np.array(datum))
    np.testing.assert_allclose(feats[:, -1], np.hypot(grid[:, 0] - 120.0, grid[:, 1] - 310.0), rtol=1e-6)
    np.testing.assert_allclose(learner.predict(feats).reshape(m.shape), m, atol=2e-6)
    with pytest.raises(ValueError, match="datum must be a finite"):
        learner.predict_map(40.0, t=5, weather=weather, datum=(1.0, float("nan")))
    with pytest.raises(ValueError, match="needs the search datum"):
        compute_features(grid[:2], np.zeros(2), np.zeros((2, 4)), learner.metadata["feature_context"], np.zeros(2),
                         learner.feature_names)
