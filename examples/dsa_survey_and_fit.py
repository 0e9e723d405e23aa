"""The DSA learner: survey the simulator, fit M̂(x, t, W), look at the map, feed it to ERPPO."""

import os

import maritime_env
from sb3_erppo import ERPPO
from sb3_erppo.dsa import DSALearner, survey
from sb3_erppo.dsa.plotting import plot_ambiguity_map
from sb3_erppo.dsa.wrappers import AmbiguityObservation

n_samples = int(os.environ.get("EXAMPLE_SURVEY_SAMPLES", 20_000))
timesteps = int(os.environ.get("EXAMPLE_TIMESTEPS", 20_000))

dataset = survey(n_samples=n_samples, preset="paper", detector="analytic", seed=0, progress=True)
train, val = dataset.split(val_fraction=0.2, seed=0)
print(f"survey: {len(dataset)} records, {dataset.labels.mean():.1%} ambiguous")

learner = DSALearner()
history = learner.fit(train, epochs=int(os.environ.get("EXAMPLE_EPOCHS", 20)), batch_size=1024, weight_decay=1e-5)
print(f"held-out val AUC during fit: {history['val_auc'][-1]:.3f}")
learner.save("dsa_learner.pt")
print("wrote", plot_ambiguity_map(learner, "ambiguity_map.png"))

# M̂ at each UAV's pose (element 0) and its neighbourhood becomes the observation key "ambiguity",
# which the actor reads and ERPPO gates its L1/L2 penalty on.
venv = AmbiguityObservation(maritime_env.make_vec_env(2, seed=0, backend="batched"), learner)
model = ERPPO("CentralizedCriticPolicy", venv, n_steps=100, batch_size=500, ambiguity_threshold=0.5, seed=0)
model.learn(timesteps)
print("actor keys:", model.policy.actor_keys)
