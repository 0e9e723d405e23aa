"""SB3 VecEnvs of maritime_env: SuperSuit fixes, the batched backend, their equivalence, and SB3 PPO smoke tests."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import maritime_env
from maritime_env import BatchedMaritimeVecEnv, make_vec_env
from maritime_env.vec_env import SuperSuitVecEnv

BACKENDS = ["supersuit", "batched"]
ACTION_TYPES = ["continuous", "discrete"]
INFO_KEYS = {"detections", "pose", "weather", "step", "locational_probabilities", "n_false_positives",
             "sun_elevation", "datum", "TimeLimit.truncated"}


def _actions(venv, rng):
    if isinstance(venv.action_space.sample(), np.ndarray) and venv.action_space.shape == (3,):
        return rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32)
    return rng.integers(0, 7, venv.num_envs)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_vec_env_contract(backend, action_type):
    venv = make_vec_env(2, seed=0, backend=backend, preset="easy", action_type=action_type, max_steps=12)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 2 * 3
    obs = venv.reset()
    assert venv.observation_space.contains({k: v[0] for k, v in obs.items()})
    assert len(venv.reset_infos) == venv.num_envs and set(venv.reset_infos[0]) == INFO_KEYS - {"TimeLimit.truncated"}
    rng = np.random.default_rng(0)
    saw_time_limit = False
    for _t in range(30):
        obs, rewards, dones, infos = venv.step(_actions(venv, rng))
        assert rewards.dtype == np.float32 and rewards.shape == (venv.num_envs,) and np.all(np.isfinite(rewards))
        assert dones.dtype == bool and dones.shape == (venv.num_envs,)
        for i in range(venv.num_envs):
            assert venv.observation_space.contains({k: v[i] for k, v in obs.items()})
            assert np.all(np.isfinite(obs["obs"][i])) and np.all(np.isfinite(obs["state"][i]))
            assert set(infos[i]) - {"terminal_observation"} == INFO_KEYS
            if dones[i]:
                terminal = infos[i]["terminal_observation"]
                assert venv.observation_space.contains(terminal)
                if infos[i]["step"] == 12:
                    # truncation at the time limit: flagged, so SB3 bootstraps from the terminal observation
                    assert infos[i]["TimeLimit.truncated"] is True
                    saw_time_limit = True
                # the step infos are the final step's, the next episode's are in reset_infos
                assert infos[i]["step"] >= 1 and venv.reset_infos[i]["step"] == 0
            else:
                assert infos[i]["TimeLimit.truncated"] is False and "terminal_observation" not in infos[i]
    assert saw_time_limit
    venv.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_distinct_seeds_per_copy_and_seed_method(backend):
    venv = make_vec_env(3, seed=5, backend=backend, preset="easy")
    obs = venv.reset()
    n_u = 3
    states = obs["state"][::n_u]
    assert not np.array_equal(states[0], states[1]) and not np.array_equal(states[1], states[2])
    # seed() works and replays; seeds are per copy (shared by the UAVs of a copy)
    assert venv.seed(5) == [5, 5, 5, 6, 6, 6, 7, 7, 7]
    np.testing.assert_array_equal(venv.reset()["state"], obs["state"])
    venv.seed(6)
    shifted = venv.reset()["state"]
    np.testing.assert_array_equal(shifted[:n_u], obs["state"][n_u:2 * n_u])  # copy 0 with seed 6 == old copy 1
    # seed=None still gives distinct copies, and two unseeded vec envs differ
    a = make_vec_env(2, backend=backend, preset="easy").reset()["state"]
    b = make_vec_env(2, backend=backend, preset="easy").reset()["state"]
    assert not np.array_equal(a[0], a[n_u]) and not np.array_equal(a, b)
    # a plain reset() after the seeded one continues the streams (a new episode, not a replay)
    venv.seed(5)
    venv.reset()
    assert not np.array_equal(venv.reset()["state"], obs["state"])


def _trajectory(backend, action_type, n_steps=45, preset="easy", **kw):
    venv = make_vec_env(3, seed=11, backend=backend, preset=preset, action_type=action_type, max_steps=20, **kw)
    rng = np.random.default_rng(1)
    out = [venv.reset(), [dict(i) for i in venv.reset_infos]]
    for _ in range(n_steps):
        out.append(venv.step(_actions(venv, rng)))
        out.append([dict(i) for i in venv.reset_infos])
    venv.close()
    return out


def _assert_same(a, b, path="root"):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    else:
        assert type(a) is type(b) or isinstance(a, np.ndarray), (path, type(a), type(b))
        np.testing.assert_array_equal(a, b, err_msg=path)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype, path


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_supersuit_and_batched_give_identical_trajectories(action_type):
    # 45 steps with max_steps 20 covers two time-limit auto-resets; infos, reset_infos and terminal obs included
    _assert_same(_trajectory("supersuit", action_type), _trajectory("batched", action_type))


def test_observe_weather_gives_every_agent_the_states_weather_on_both_backends():
    kw = {"observe_weather": True}
    batched = _trajectory("batched", "continuous", n_steps=25, **kw)
    _assert_same(_trajectory("supersuit", "continuous", n_steps=25, **kw), batched)
    # storm: the weather changes within the episode, so the agents' copy must follow it step by step, on both backends
    _assert_same(_trajectory("supersuit", "continuous", n_steps=25, preset="storm", **kw),
                 _trajectory("batched", "continuous", n_steps=25, preset="storm", **kw))
    plain = _trajectory("batched", "continuous", n_steps=25)
    venv = make_vec_env(3, seed=11, backend="batched", preset="storm", observe_weather=True)
    core = venv.core
    n_u, k = core.n_uavs, core.config.max_detections
    o = 6 + 3 * (n_u - 1) + 5 * k
    w0 = 3 * n_u + 6 * core.n_objects
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(10):
        np.testing.assert_array_equal(obs["obs"][:, o:o + 6], obs["state"][:, w0:w0 + 6])
        obs, *_ = venv.step(_actions(venv, rng))
    assert venv.observation_space["obs"].shape[0] == make_vec_env(1, preset="storm").observation_space["obs"].shape[0] + 6
    # the rest of the observation is the one without it, the sensed visibility still last (easy: 3 UAVs)
    o_easy = 6 + 3 * 2 + 5 * k
    np.testing.assert_array_equal(np.delete(batched[0]["obs"], np.s_[o_easy:o_easy + 6], axis=1), plain[0]["obs"])
    with pytest.raises(ValueError, match="observe_weather=1: allowed True or False"):
        make_vec_env(1, preset="easy", observe_weather=1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_minimal_infos_same_trajectory_and_only_sb3_keys(backend):
    full = _trajectory(backend, "continuous", n_steps=45)
    minimal = _trajectory(backend, "continuous", n_steps=45, infos="minimal")
    assert all(info == {} for info in minimal[1])  # reset infos
    saw_done = False
    for step_full, step_min in zip(full[2::2], minimal[2::2], strict=True):
        obs_f, rew_f, done_f, infos_f = step_full
        obs_m, rew_m, done_m, infos_m = step_min
        _assert_same(obs_f, obs_m)
        _assert_same((rew_f, done_f), (rew_m, done_m))
        for i, (info_f, info_m) in enumerate(zip(infos_f, infos_m, strict=True)):
            expected = {"TimeLimit.truncated", "terminal_observation"} if done_m[i] else {"TimeLimit.truncated"}
            assert set(info_m) == expected
            assert info_m["TimeLimit.truncated"] is info_f["TimeLimit.truncated"]
            if done_m[i]:
                saw_done = True
                _assert_same(info_m["terminal_observation"], info_f["terminal_observation"])
    assert saw_done
    assert all(info == {} for r in minimal[3::2] for info in r)


def test_minimal_infos_refused_where_nothing_else_gives_the_simulator_keys():
    """SuperSuit's minimal infos have no frame arrays: what reads the simulator's keys refuses them."""
    from sb3_erppo.dsa.callbacks import DSACallback
    from sb3_erppo.dsa import DSALearner
    from sb3_erppo.search.evaluation import evaluate, random_policy
    from sb3_erppo.dsa.wrappers import AmbiguityObservation

    venv = make_vec_env(1, seed=0, backend="supersuit", preset="easy", infos="minimal")
    with pytest.raises(ValueError, match=r"AmbiguityObservation.*infos='full'\), got infos='minimal'"):
        AmbiguityObservation(venv, DSALearner())
    with pytest.raises(ValueError, match=r"evaluate.*infos='full'"):
        evaluate(random_policy(venv), VecMonitor(venv), n_episodes=1)
    model = PPO("MultiInputPolicy", VecMonitor(venv), n_steps=8, batch_size=8, n_epochs=1)
    with pytest.raises(ValueError, match=r"DSACallback.*infos='full'"):
        model.learn(8, callback=DSACallback(DSALearner()))


def _frame_rows(frames, i):
    from maritime_env.core import WEATHER_KEYS

    return {"pose": frames.pose[i], "step": frames.step[i], "weather": dict(zip(WEATHER_KEYS, frames.weather[i], strict=True)),
            "sun_elevation": frames.sun_elevation[i], "datum": frames.datum[i], "detections": frames.detections[i],
            "locational_probabilities": frames.locational_probabilities[i],
            "n_false_positives": frames.n_false_positives[i]}


def _assert_same_info(frame_row, info):
    for key, value in frame_row.items():
        if key == "weather":
            assert value == pytest.approx(info[key]), key
        else:
            np.testing.assert_array_equal(np.asarray(value), np.asarray(info[key]), err_msg=key)


@pytest.mark.parametrize("infos", ["full", "minimal"])
def test_frame_arrays_hold_what_the_infos_hold(infos):
    """``step_frames`` = the step's infos (terminal frames included), ``current_frames`` = the frames behind the
    returned observations (``reset_infos`` where an episode just ended), in either infos mode; and they keep their
    values after later steps."""
    reference = make_vec_env(2, seed=5, backend="batched", preset="easy", max_steps=4)
    venv = make_vec_env(2, seed=5, backend="batched", preset="easy", max_steps=4, infos=infos)
    reference.reset()
    venv.reset()
    for i in range(venv.num_envs):
        _assert_same_info(_frame_rows(venv.current_frames, i), reference.reset_infos[i])
    rng = np.random.default_rng(0)
    kept, any_done = [], False
    for _ in range(9):
        actions = _actions(venv, rng)
        _, _, dones, ref_infos = reference.step(actions)
        venv.step(actions)
        for i in range(venv.num_envs):
            _assert_same_info(_frame_rows(venv.step_frames, i), ref_infos[i])
            _assert_same_info(_frame_rows(venv.current_frames, i),
                              reference.reset_infos[i] if dones[i] else ref_infos[i])
        kept.append((venv.step_frames, [dict(i) for i in ref_infos]))
        any_done |= bool(dones.any())
    assert any_done
    for frames, ref in kept:  # nothing later wrote into them
        for i in range(venv.num_envs):
            _assert_same_info(_frame_rows(frames, i), ref[i])
    with pytest.raises(ValueError):
        venv.step_frames.detections[0, 0, 0] = 1.0  # read-only


def test_what_reads_the_simulator_keys_gives_the_same_from_frames_and_from_infos():
    """The DSA wrapper, the DSA callback's records and the evaluation on the batched env with minimal infos (frame
    arrays) equal what they give from SuperSuit's full infos on the same episodes."""
    from sb3_erppo.dsa import DSALearner, survey
    from sb3_erppo.dsa.callbacks import DSACallback
    from sb3_erppo.dsa.wrappers import AmbiguityObservation
    from sb3_erppo.search.evaluation import evaluate, random_policy

    learner = DSALearner(hidden_sizes=(8,), seed=0)
    learner.fit(survey(2000, preset="easy", seed=0), epochs=1)
    kwargs = dict(seed=3, preset="easy", max_steps=6)
    by_infos = AmbiguityObservation(VecMonitor(make_vec_env(2, backend="supersuit", **kwargs)), learner)
    by_frames = AmbiguityObservation(VecMonitor(make_vec_env(2, backend="batched", infos="minimal", **kwargs)), learner)
    np.testing.assert_allclose(by_infos.reset()["ambiguity"], by_frames.reset()["ambiguity"], atol=1e-6)
    records = [DSACallback(learner), DSACallback(learner)]
    for callback in records:
        callback.set_env_config(by_frames.get_attr("config", [0])[0])
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(14):
        actions = _actions(by_infos, rng)
        obs_i, _, dones, infos_i = by_infos.step(actions)
        obs_f, _, _, infos_f = by_frames.step(actions)
        np.testing.assert_allclose(obs_i["ambiguity"], obs_f["ambiguity"], atol=1e-6)
        for i in np.flatnonzero(dones):
            ended += 1
            np.testing.assert_allclose(infos_i[i]["terminal_observation"]["ambiguity"],
                                       infos_f[i]["terminal_observation"]["ambiguity"], atol=1e-6)
        records[0].add_infos(list(infos_i))
        records[1].add_frames(by_frames.venv.venv.step_frames)
    assert ended and len(records[0].buffer) == len(records[1].buffer) > 0
    for name in ("features", "confidences", "labels"):
        np.testing.assert_array_equal(getattr(records[0].buffer, name), getattr(records[1].buffer, name))
    episodes = [evaluate(random_policy(v, seed=2), VecMonitor(v), n_episodes=4)
                for v in (make_vec_env(2, backend="supersuit", **kwargs),
                          make_vec_env(2, backend="batched", infos="minimal", **kwargs))]
    np.testing.assert_equal(episodes[0], episodes[1])


@pytest.mark.parametrize("backend", BACKENDS)
def test_infos_keep_their_values_after_later_steps_and_resets(backend):
    # infos hand out views of the step's arrays: a later step or an auto-reset must never write into them
    venv = make_vec_env(2, seed=4, backend=backend, preset="easy", max_steps=6)
    venv.reset()
    rng = np.random.default_rng(0)
    kept = []
    for _ in range(14):
        _, _, _, infos = venv.step(_actions(venv, rng))
        kept.append((infos, [{k: np.array(v, copy=True) for k, v in i.items() if isinstance(v, np.ndarray)}
                             for i in infos]))
    for infos, snapshot in kept:
        for info, values in zip(infos, snapshot, strict=True):
            for key, value in values.items():
                np.testing.assert_array_equal(info[key], value, err_msg=key)
    # at an auto-reset the step's info is the final step's: its pose is the terminal observation's, not the new
    # episode's (a reset that wrote the pose array in place would break this)
    cfg = maritime_env.make_config("easy", max_steps=6)
    n_done = 0
    for infos, _ in kept:
        for info in infos:
            if "terminal_observation" in info:
                pose_norm = info["terminal_observation"]["obs"][:3].astype(np.float64)
                x, y = (pose_norm[:2] + 1.0) * cfg.area_size / 2.0
                z = (pose_norm[2] + 1.0) * (cfg.max_altitude - cfg.min_altitude) / 2.0 + cfg.min_altitude
                np.testing.assert_allclose(info["pose"], [x, y, z], atol=1e-3 * cfg.max_altitude)
                n_done += 1
    assert n_done == 2 * venv.num_envs  # two time-limit endings in 14 steps
    venv.close()


def test_buffer_ring_reuses_only_arrays_nobody_holds():
    from maritime_env._buffers import BufferRing

    ring = BufferRing(size=2)
    first = ring.take((4, 3), np.float32)
    first_id = id(first)
    view = first[1:]
    del first
    second = ring.take((4, 3), np.float32)
    assert id(second) != first_id  # a view of the first is still alive
    del view
    second_id = id(second)
    del second
    third = ring.take((4, 3), np.float32)
    assert id(third) == first_id  # nothing refers to the first any more: the oldest free array comes back
    assert id(ring.take((4, 3), np.float32)) == second_id
    assert ring.take((5, 3), np.float32).shape == (5, 3)  # another shape: a new array, never a wrong one
    with pytest.raises(ValueError, match="size=0"):
        BufferRing(size=0)


def test_batched_step_never_reuses_frozen_or_weakly_referenced_arrays():
    import weakref

    venv = make_vec_env(2, seed=0, backend="batched", preset="easy", infos="minimal")
    actions = np.zeros((venv.num_envs, 3), np.float32)
    obs = venv.reset()
    obs["state"].flags.writeable = False  # a caller may freeze what it was given, then drop it
    del obs
    venv.step(actions)
    obs = venv.reset()
    ref, snapshot = weakref.ref(obs["state"]), obs["state"].copy()  # the array itself, not a view of it
    del obs
    for _ in range(4):
        venv.step(actions)
    assert ref() is None or np.array_equal(ref(), snapshot)  # a weak reference never sees later steps' values


@pytest.mark.parametrize("backend", BACKENDS)
def test_observations_held_by_the_caller_are_never_overwritten(backend):
    # the batched step writes into arrays of earlier steps that nothing holds any more: a run that keeps every
    # observation must see the same values as a run that keeps copies and drops the originals
    def run(hold):
        venv = make_vec_env(3, seed=5, backend=backend, preset="easy", max_steps=7)
        obs = venv.reset()
        rng = np.random.default_rng(2)
        held, copies = [], []
        for _ in range(20):
            obs, rewards, _, infos = venv.step(_actions(venv, rng))
            if hold:
                held.append((obs, rewards, infos[1]["detections"]))
            copies.append((
                {k: v.copy() for k, v in obs.items()}, rewards.copy(), infos[1]["detections"].copy()))
        venv.close()
        return held, copies

    held, at_step = run(hold=True)
    _, dropped = run(hold=False)
    for (obs, rewards, det), (obs_then, rewards_then, det_then), (obs_other, _, det_other) in zip(
            held, at_step, dropped, strict=True):
        for key in obs:
            np.testing.assert_array_equal(obs[key], obs_then[key])  # unchanged since it was handed out
            np.testing.assert_array_equal(obs_then[key], obs_other[key])  # reuse changes no value
        np.testing.assert_array_equal(rewards, rewards_then)
        np.testing.assert_array_equal(det, det_then)
        np.testing.assert_array_equal(det_then, det_other)


def test_supersuit_and_batched_identical_with_terminations():
    # a close, calm start makes the easy preset terminate (all objects confirmed) at different steps per copy
    def run(backend):
        venv = make_vec_env(3, seed=2, backend=backend, preset="easy", action_type="discrete",
                            initial_altitude_range=(10.0, 12.0), person_spread=5.0, area_size=60.0,
                            max_altitude=60.0, wave_amplitude_range=(4.0, 5.0), fog_range=(0.0, 0.0),
                            rain_range=(0.0, 0.0))
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        n_term = 0
        for _ in range(60):
            step = venv.step(rng.integers(0, 7, venv.num_envs))
            n_term += sum(d and not i["TimeLimit.truncated"] for d, i in zip(step[2], step[3], strict=True))
            out.append(step)
        return out, n_term

    (a, n_a), (b, n_b) = run("supersuit"), run("batched")
    assert n_a > 0 and n_a == n_b
    _assert_same(a, b)


@pytest.mark.slow
def test_supersuit_multiprocess_seeds_match_batched():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mp = make_vec_env(4, seed=3, backend="supersuit", num_cpus=2, preset="easy")
    try:
        batched = make_vec_env(4, seed=3, backend="batched", preset="easy")
        np.testing.assert_array_equal(mp.reset()["state"], batched.reset()["state"])
        _assert_same(mp.reset_infos, batched.reset_infos)
        rng = np.random.default_rng(0)
        for _ in range(3):
            actions = _actions(mp, rng)
            _assert_same(mp.step(actions), batched.step(actions))
    finally:
        mp.close()


def test_batched_attributes_and_methods():
    venv = make_vec_env(2, seed=0, backend="batched", preset="easy")
    assert isinstance(venv, BatchedMaritimeVecEnv)
    venv.reset()
    assert venv.get_attr("n_uavs") == [3] * 6
    assert venv.get_attr("agent", indices=[0, 4]) == ["uav_0", "uav_1"]
    assert venv.env_is_wrapped(VecMonitor) == [False] * 6
    states = venv.env_method("state", indices=[0, 3])
    assert states[0].shape == venv.observation_space["state"].shape
    with pytest.raises(AttributeError):
        venv.get_attr("does_not_exist")


def test_supersuit_attributes_and_methods():
    venv = make_vec_env(2, seed=0, backend="supersuit", preset="easy")
    assert isinstance(venv, SuperSuitVecEnv)
    obs = venv.reset()
    assert venv.get_attr("max_steps") == [100] * 6
    state = venv.env_method("state", indices=[3])[0]
    np.testing.assert_array_equal(state, obs["state"][3])


def test_vec_monitor_records_episodes():
    venv = VecMonitor(make_vec_env(2, seed=0, backend="batched", preset="easy", max_steps=5))
    venv.reset()
    episodes = []
    for _ in range(5):
        _, _, _dones, infos = venv.step(np.zeros((venv.num_envs, 3), np.float32))
        episodes += [i["episode"] for i in infos if "episode" in i]
    assert len(episodes) == venv.num_envs and episodes[0]["l"] == 5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_envs": 0}, "n_envs=0"),
        ({"n_envs": 2, "backend": "ray"}, "backend='ray'.*'supersuit', 'batched'"),
        ({"n_envs": 2, "num_cpus": -1}, "num_cpus=-1"),
        ({"n_envs": 2, "seed": -3}, "seed=-3"),
        ({"n_envs": 2, "n_uavs": 0}, "n_uavs=0"),
        ({"n_envs": 2, "preset": "nope"}, "preset='nope'"),
        ({"n_envs": 2, "infos": "lean"}, "infos='lean'.*'full', 'minimal'"),
    ],
)
def test_make_vec_env_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vec_env(**kwargs)


@pytest.mark.parametrize("backend", BACKENDS)
def test_vec_env_bad_actions(backend):
    venv = make_vec_env(1, seed=0, backend=backend, preset="easy")
    venv.reset()
    bad = np.zeros((venv.num_envs, 3), np.float32)
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        venv.step(bad)
    venv = make_vec_env(1, seed=0, backend=backend, preset="easy", action_type="discrete")
    venv.reset()
    with pytest.raises(ValueError, match="discrete actions"):
        venv.step(np.array([0, 9, 1]))


@pytest.mark.parametrize(("backend", "action_type"), [("batched", "continuous"), ("batched", "discrete"),
                                                      ("supersuit", "continuous"), ("supersuit", "discrete")])
def test_ppo_smoke(backend, action_type):
    venv = make_vec_env(2, seed=0, backend=backend, preset="easy", action_type=action_type)
    model = PPO("MultiInputPolicy", venv, n_steps=16, batch_size=48, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=2 * 16 * venv.num_envs)  # two updates
    assert model.num_timesteps == 2 * 16 * venv.num_envs
    action, _ = model.predict({k: v[:1] for k, v in venv.reset().items()}, deterministic=True)
    assert venv.action_space.contains(action[0])


def test_package_exports():
    for name in ("parallel_env", "env", "MaritimeSearchConfig", "PRESETS", "make_vec_env", "BatchedMaritimeVecEnv"):
        assert hasattr(maritime_env, name)


def test_the_wrapper_forwards_the_simulators_reset_infos_after_an_auto_reset():
    """On the frames path the wrapper's ``reset_infos`` stay those of the simulator (SB3's wrappers keep their own)."""
    from sb3_erppo.dsa import DSALearner, survey
    from sb3_erppo.dsa.wrappers import AmbiguityObservation

    learner = DSALearner(hidden_sizes=(4,), seed=0)
    learner.fit(survey(500, preset="easy", seed=0), epochs=1)
    base = make_vec_env(1, seed=2, backend="batched", preset="easy", max_steps=3)
    wrapper = AmbiguityObservation(VecMonitor(base), learner)
    wrapper.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        _, _, dones, _ = wrapper.step(_actions(wrapper, rng))
    assert dones.all()
    for mine, theirs in zip(wrapper.reset_infos, base.reset_infos, strict=True):
        np.testing.assert_array_equal(mine["pose"], theirs["pose"])
        assert mine["step"] == 0
