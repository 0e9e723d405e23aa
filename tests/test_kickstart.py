"""Kickstarting from a reference policy (sb3_erppo.kickstart)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_erppo.kickstart import KickstartCallback, kickstart_settings
from sb3_erppo.zoo.run import RunSpec, build_run


def _run(env_id="MaritimeSearch-v1", kickstart=None, n_timesteps=4000, algo="mappo"):
    overrides = {"dsa": None, "n_steps": 8, "batch_size": 48}
    if kickstart is not None:
        overrides["kickstart"] = kickstart
    spec = RunSpec.from_config(algo, env_id, overrides=overrides, env_kwargs={"preset": "easy"}, seed=0,
                               n_timesteps=n_timesteps).replace(n_envs=4)
    th.set_num_threads(1)
    return build_run(spec, device="cpu", monitor=False)


def _gap(run, teacher_name="lawnmower", steps=40):
    """Mean |deterministic action − teacher action| on states the teacher flies (fresh env copies)."""
    from sb3_erppo.evaluation import reference_policy

    venv = run.make_eval_env(4)
    teacher = reference_policy(teacher_name, venv, seed=0)
    obs, gaps = venv.reset(), []
    for _ in range(steps):
        label = teacher(obs)
        mine, _ = run.model.predict(obs, deterministic=True)
        gaps.append(np.mean(np.abs(mine - label)))
        obs, *_ = venv.step(label)
    return float(np.mean(gaps))


def test_the_kickstarted_policy_imitates_its_teacher_and_the_teacher_steps_count():
    kick = {"teacher": "lawnmower", "steps": 6000, "rounds": 3, "epochs": 20, "batch_size": 256, "max_share": 1.0}
    run = _run(kickstart=kick, n_timesteps=6000)
    before = _gap(run)
    run.model.learn(6000, callback=run.callbacks)
    callback = run.callbacks[0]
    assert isinstance(callback, KickstartCallback) and callback.done
    # the kickstart's 3 rounds of 166 steps of 12 agents count; one rollout of 8 steps then reaches the budget
    kicked = sum(h["agent_steps"] for h in callback.history)
    assert kicked == 3 * (6000 // (3 * 12)) * 12 and run.model.num_timesteps == kicked + 8 * 12
    assert [h["beta"] for h in callback.history] == [1.0, 0.5, 0.0]
    assert callback.history[0]["teacher_share"] == 1.0 and callback.history[-1]["teacher_share"] == 0.0
    assert 0.0 < callback.history[1]["teacher_share"] < 1.0  # β = 0.5: some oceans flown by each
    # MAPPO's value normalizer (mappo.yml) was fed the rounds' returns, as ERPPO's train() feeds it each rollout's
    assert float(run.model.policy.value_normalizer.debiasing_term) > 0.0
    after = _gap(run)
    assert after < 0.7 * before, (before, after)  # it flies much closer to the sweep than the untrained policy


def test_learning_goes_on_after_the_kickstart_and_a_second_learn_does_not_repeat_it():
    run = _run(kickstart={"teacher": "datum", "steps": 1200, "rounds": 2}, n_timesteps=3000)
    run.model.learn(3000, callback=run.callbacks)
    assert run.model.num_timesteps >= 3000 and len(run.callbacks[0].history) == 2
    run.model.learn(500, callback=run.callbacks, reset_num_timesteps=False)
    assert len(run.callbacks[0].history) == 2


def test_a_discrete_learner_kickstarts_by_cross_entropy():
    run = _run("MaritimeSearchDiscrete-v1", kickstart={"teacher": "lawnmower", "steps": 3000, "rounds": 2,
                                                         "epochs": 10, "batch_size": 256}, n_timesteps=3000)
    run.model.learn(3000, callback=run.callbacks)
    history = run.callbacks[0].history
    assert "agreement" in history[0] and history[-1]["actor_nll"] < history[0]["actor_nll"]


@pytest.mark.parametrize("kwargs, message", [
    ({"teacher": "oracle"}, "teacher='oracle' (the oracle reads the true positions): allowed"),
    ({"teacher": "sweep"}, "teacher='sweep': allowed"),
    ({"teacher": "greedy", "steps": 0}, "steps=0: allowed an integer >= 1"),
    ({"teacher": "greedy", "rounds": 1.5}, "rounds=1.5"),
    ({"teacher": "greedy", "vf_coef": -1.0}, "vf_coef=-1.0"),
    ({"teacher": "greedy", "learning_rate": 0.0}, "learning_rate=0.0"),
    ({"teacher": "greedy", "anchor_schedule": "cosine"}, "anchor_schedule='cosine': allowed ['linear', 'constant']"),
    ({"teacher": "greedy", "critic_warmup_steps": -5}, "critic_warmup_steps=-5: allowed an integer >= 0"),
])
def test_bad_kickstart_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        KickstartCallback(**kwargs)


def test_the_yaml_block_is_checked_and_needs_an_on_policy_learner():
    assert kickstart_settings({"teacher": "greedy", "steps": 1e6}) == {"teacher": "greedy", "steps": 1e6}
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['step'\] in 'kickstart'"):
        kickstart_settings({"teacher": "greedy", "step": 10})
    with pytest.raises(ValueError, match="needs a 'teacher'"):
        kickstart_settings({"steps": 10})
    with pytest.raises(ValueError, match=r"kickstart\.steps='many' has the wrong type"):
        kickstart_settings({"teacher": "greedy", "steps": "many"})
    with pytest.raises(ValueError, match="a 'kickstart' block needs an on-policy algorithm"):
        RunSpec.from_config("sac", "MaritimeSearch-v1", overrides={"kickstart": {"teacher": "greedy"}},
                            env_kwargs={"preset": "easy"}, n_timesteps=10)


def test_the_anchor_keeps_imitating_at_a_falling_step_size_then_frees_the_labels():
    kick = {"teacher": "lawnmower", "steps": 1200, "rounds": 2, "anchor_steps": 960, "anchor_batches": 2}
    run = _run(kickstart=kick, n_timesteps=1200 + 1500)
    run.model.learn(2700, callback=run.callbacks)
    callback = run.callbacks[0]
    rates = [h["learning_rate"] for h in callback.anchor_history]
    # rollouts of 96 agent-steps: before each one after an update, while the anchor's 960 agent-steps last, at a step
    # size falling linearly from the fit's to 0; then the labels are freed
    assert 7 <= len(rates) <= 10 and all(a > b for a, b in itertools.pairwise(rates))
    start = sum(h["agent_steps"] for h in callback.history)
    lr = float(run.model.lr_schedule(1.0))
    for h in callback.anchor_history:
        assert h["learning_rate"] == pytest.approx(lr * (1.0 - (h["timesteps"] - start) / 960))
    assert callback.anchor_history[0]["timesteps"] > start and callback._data is None
    with pytest.raises(ValueError, match="anchor_steps=-1"):
        KickstartCallback("greedy", anchor_steps=-1)


def test_a_constant_anchor_keeps_the_fits_step_size():
    kick = {"teacher": "lawnmower", "steps": 1200, "rounds": 2, "anchor_steps": 2000, "anchor_batches": 2,
            "anchor_schedule": "constant"}
    run = _run(kickstart=kick, n_timesteps=1200 + 960)
    run.model.learn(2160, callback=run.callbacks)
    callback = run.callbacks[0]
    lr = float(run.model.lr_schedule(1.0))
    assert len(callback.anchor_history) >= 4  # before every rollout after an update, to the end of the run
    assert all(h["learning_rate"] == lr for h in callback.anchor_history)  # linear would fall ~5 % per rollout
    assert callback._data is not None  # the labels are kept while the anchor lasts


def test_the_critic_warms_up_on_the_kickstarted_policy_before_the_actor_learns():
    kick = {"teacher": "lawnmower", "steps": 1200, "rounds": 2, "critic_warmup_steps": 200, "max_share": 1.0}
    run = _run(kickstart=kick, n_timesteps=1200 + 96 * 5)
    callback, policy = run.callbacks[0], run.model.policy
    actor = [n for n, _ in policy.named_parameters() if not n.startswith(("vf_features_extractor", "mlp_extractor.value",
                                                                           "value_net"))]
    critic = [n for n, _ in policy.named_parameters() if n not in actor]
    assert actor and critic
    snapshots = []

    class Snap(BaseCallback):  # the weights each rollout acts with (after the previous update)
        def _on_rollout_start(self) -> None:
            snapshots.append({n: p.detach().clone() for n, p in policy.named_parameters()})

        def _on_step(self) -> bool:
            return True

    run.model.learn(1200 + 96 * 5, callback=[*run.callbacks, Snap()])
    # rollouts of 96 agent-steps after the kickstart: the updates after the first two (96, 192 <= 200 agent-steps)
    # train the critic alone; from the third on the actor learns too
    assert len(snapshots) == 5

    def moved(a, b, names):
        return any(not th.equal(a[n], b[n]) for n in names)

    assert not moved(snapshots[0], snapshots[2], actor) and moved(snapshots[0], snapshots[2], critic)
    assert moved(snapshots[2], snapshots[4], actor)
    assert all(p.requires_grad for p in policy.parameters()) and callback._warmup_end is None


@pytest.mark.parametrize("share", [True, False])
def test_the_warm_up_freezes_all_but_the_value_function_of_an_sb3_policy(share):
    spec = RunSpec.from_config("ppo", "MaritimeSearch-v1", overrides={
        "dsa": None, "n_steps": 8, "batch_size": 48, "policy": "MultiInputPolicy",
        "policy_kwargs": f"dict(share_features_extractor={share})",
        "kickstart": {"teacher": "datum", "steps": 600, "rounds": 2, "critic_warmup_steps": 10**6}},
        env_kwargs={"preset": "easy"}, seed=0, n_timesteps=1200).replace(n_envs=2)
    run = build_run(spec, device="cpu", monitor=False)
    callback = run.callbacks[0]
    callback.init_callback(run.model)
    assert run.model.policy.share_features_extractor is share
    frozen = {id(p) for p in callback._actor_parameters()}
    value_own = [run.model.policy.value_net, run.model.policy.mlp_extractor.value_net]
    if not share:
        value_own.append(run.model.policy.vf_features_extractor)
    value_ids = {id(p) for m in value_own for p in m.parameters()}
    assert frozen and not frozen & value_ids  # the value function's own layers learn
    assert frozen | value_ids == {id(p) for p in run.model.policy.parameters()}  # everything else is frozen
    assert {id(p) for p in run.model.policy.action_net.parameters()} <= frozen
    if share:
        assert {id(p) for p in run.model.policy.features_extractor.parameters()} <= frozen


def test_a_budget_that_ends_in_the_warm_up_thaws_the_actor_and_the_anchor_waits_for_it():
    kick = {"teacher": "lawnmower", "steps": 1200, "rounds": 2, "critic_warmup_steps": 10**6, "anchor_steps": 10**6,
            "anchor_batches": 2, "max_share": 1.0}
    run = _run(kickstart=kick, n_timesteps=1200 + 96 * 3)
    run.model.learn(1200 + 96 * 3, callback=run.callbacks)
    callback = run.callbacks[0]
    assert callback.anchor_history == []  # the actor stayed frozen: no anchor step moved it (nor raised)
    assert all(p.requires_grad for p in run.model.policy.parameters()) and callback._warmup_end is None
    before = {n: p.detach().clone() for n, p in run.model.policy.named_parameters()}
    run.model.learn(96 * 2, callback=run.callbacks)  # a second learn(): the actor learns, the anchor holds
    moved = [n for n, p in run.model.policy.named_parameters() if not th.equal(before[n], p)]
    assert any(n.startswith("action_net") for n in moved) and len(callback.anchor_history) >= 1


def test_a_small_budget_caps_the_kickstart_at_its_share():
    run = _run(kickstart={"teacher": "datum", "steps": 1_000_000, "rounds": 2}, n_timesteps=960)
    run.model.learn(960, callback=run.callbacks)
    kicked = sum(h["agent_steps"] for h in run.callbacks[0].history)
    assert kicked == 480 and run.model.num_timesteps == 960  # half the budget (max_share 0.5), PPO the rest
    with pytest.raises(ValueError, match="max_share=0"):
        KickstartCallback("datum", max_share=0)


def test_under_vecnormalize_the_teacher_reads_the_simulators_observations():
    seen = []

    def teacher(venv):
        from sb3_erppo.evaluation import reference_policy

        datum = reference_policy("datum", venv)

        def act(obs):
            seen.append(float(np.max(np.abs(obs["obs"]))))
            return datum(obs)
        return act

    spec = RunSpec.from_config("mappo", "MaritimeSearch-v1", overrides={"dsa": None, "n_steps": 8, "batch_size": 48,
                                                                       "normalize": True},
                               env_kwargs={"preset": "easy"}, seed=0, n_timesteps=960).replace(n_envs=4)
    run = build_run(spec, device="cpu", monitor=False)
    callback = KickstartCallback(teacher, steps=480, rounds=2)
    run.model.learn(960, callback=[callback])
    # the simulator's observations are in [-1, 1]; normalized ones are not (at the start they are about ±10)
    assert len(seen) == 2 * (480 // (2 * 12)) and max(seen) <= 1.0 + 1e-6


def test_a_horizon_cut_is_bootstrapped_with_the_critic_as_sb3_does():
    run = _run(kickstart=None)
    callback = KickstartCallback("datum")
    callback.init_callback(run.model)
    obs = run.env.reset()
    run.model._last_obs = obs
    last = {k: v[1] for k, v in obs.items()}
    infos = [{} for _ in range(run.env.num_envs)]
    infos[1] = {"TimeLimit.truncated": True, "terminal_observation": last}
    infos[2] = {"TimeLimit.truncated": False, "terminal_observation": last}  # terminated: no bootstrap
    done = np.zeros(run.env.num_envs, dtype=bool)
    done[[1, 2]] = True
    reward = callback._bootstrap_truncated(np.ones(run.env.num_envs, np.float32), done, infos, 0.9)
    with th.no_grad():
        value = run.model.policy.predict_values(
            {k: th.as_tensor(v[None]) for k, v in last.items()}).item()
    assert reward[1] == pytest.approx(1.0 + 0.9 * value, rel=1e-5)
    assert np.all(np.delete(reward, 1) == 1.0)


def test_a_loaded_model_is_not_kickstarted_again(tmp_path):
    run = _run(kickstart={"teacher": "datum", "steps": 480, "rounds": 2}, n_timesteps=480)
    run.model.save(tmp_path / "model.zip")
    again = build_run(run.spec, device="cpu", monitor=False, load_model=tmp_path / "model.zip")
    assert not any(isinstance(c, KickstartCallback) for c in again.callbacks)


def test_the_dsa_learner_records_the_kickstarts_steps():
    from sb3_erppo.dsa import DSACallback

    spec = RunSpec.from_config("erppo", "MaritimeSearch-v1", overrides={
        "n_steps": 8, "batch_size": 48, "kickstart": {"teacher": "datum", "steps": 960, "rounds": 2},
        "dsa": {"survey_samples": 2000, "fit_epochs": 2, "retrain_freq": 100_000}},
        env_kwargs={"preset": "easy"}, seed=0, n_timesteps=960).replace(n_envs=4)
    run = build_run(spec, device="cpu", monitor=False)
    kick, dsa = run.callbacks[0], next(c for c in run.callbacks if isinstance(c, DSACallback))
    assert kick.dsa_callback is dsa
    run.model.learn(960, callback=run.callbacks)
    assert len(dsa.buffer) > 0 and dsa.last_retrain_timestep == 0  # records from the kickstart, no early refit


def test_the_sample_store_keeps_the_newest_steps_and_the_state_once_per_ocean():
    from gymnasium import spaces

    from sb3_erppo.kickstart import _SampleStore

    space = spaces.Dict({"obs": spaces.Box(-1, 1, (2,)), "state": spaces.Box(-1, 1, (3,))})
    store = _SampleStore(space, spaces.Discrete(7), capacity=3, n_envs=4, n_uavs=2)  # 2 oceans of 2 UAVs
    steps = []
    for t in range(5):  # 5 steps into a ring of 3: steps 2, 3, 4 are held
        obs = {"obs": np.arange(8, dtype=np.float32).reshape(4, 2) + 10 * t,
               "state": np.repeat(np.arange(6, dtype=np.float32).reshape(2, 3) + 100 * t, 2, axis=0)}
        steps.append(obs)
        store.add(obs, np.arange(4) + t)
    store.set_returns(0, np.arange(20, dtype=np.float32).reshape(5, 4))  # steps 0 and 1 are gone: skipped
    assert len(store) == 12 and store.obs["state"].shape == (3, 2, 3)  # one state row per ocean
    obs, action, ret = store.batch(np.arange(12))
    for i in range(12):
        t, e = 2 + i // 4, i % 4
        assert np.array_equal(obs["obs"][i], steps[t]["obs"][e]) and np.array_equal(obs["state"][i], steps[t]["state"][e])
        assert action[i] == e + t and ret[i] == 4 * t + e
    # a step whose UAVs see different states makes the key a per-agent one, keeping what was stored (and says so)
    odd = {"obs": steps[0]["obs"], "state": np.arange(12, dtype=np.float32).reshape(4, 3)}
    with pytest.warns(UserWarning, match="'state' rows"):
        store.add(odd, np.zeros(4))
    assert "state" not in store.shared and store.obs["state"].shape == (3, 4, 3)
    obs, _, _ = store.batch(np.arange(12))
    assert np.array_equal(obs["state"][:4], steps[3]["state"]) and np.array_equal(obs["state"][8:], odd["state"])
    with pytest.raises(ValueError, match=r"observation keys \['obs'\] differ"):
        store.add({"obs": steps[0]["obs"]}, np.zeros(4))

    # continuous actions: float32 rows of the action's shape
    boxed = _SampleStore(space, spaces.Box(-1, 1, (3,)), capacity=2, n_envs=4, n_uavs=2)
    boxed.add(steps[0], np.full((4, 3), 0.25))
    _, action, _ = boxed.batch(np.arange(4))
    assert boxed.action.dtype == np.float32 and boxed.action.shape == (2, 4, 3) and np.all(action == 0.25)


def test_a_buffer_smaller_than_one_step_is_refused():
    run = _run(kickstart={"teacher": "lawnmower", "steps": 1200, "rounds": 2, "buffer_size": 5}, n_timesteps=2400)
    with pytest.raises(ValueError, match="buffer_size=5 holds less than one step of the VecEnv's 12 sub-envs"):
        run.model.learn(2400, callback=run.callbacks)


def test_a_small_buffer_fits_on_the_newest_steps_only():
    kick = {"teacher": "lawnmower", "steps": 1200, "rounds": 2, "buffer_size": 240, "anchor_steps": 10_000,
            "max_share": 1.0}
    run = _run(kickstart=kick, n_timesteps=1296)
    run.model.learn(1296, callback=run.callbacks)
    callback = run.callbacks[0]
    # 12 agents: 240 agent-steps are the newest 20 env steps; the anchor kept the store for its rollout
    assert callback._data is not None and len(callback._data) == 240
    assert callback._data.written == 2 * (1200 // 24) and callback._data.obs["state"].shape[1] == 4  # 4 oceans
