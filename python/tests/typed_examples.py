"""The notebook API as a user writes it, checked by ``mypy --strict``
(``test_examples.py``); not a test module itself."""

from typing import Any, Dict

import numpy as np

import uada


def train_and_act(data: str) -> Dict[str, Any]:
    run: uada.Run = uada.run({"dataset": {"path": data}, "learner": {"steps": 100}}, progress=False, learner={"hidden": [16, 16]})
    policy: uada.Policy = run.policy(threads=2)
    acts: np.ndarray = policy.predict(np.zeros((4, policy.obs_dim), np.float32))
    critic: uada.Critic = run.critic()
    q1, q2 = critic.q(np.zeros((4, critic.obs_dim)), acts)
    var, eps = critic.uncertainty(np.zeros((4, critic.obs_dim)), acts, mc_samples=10)
    res: Dict[str, Any] = uada.evaluate(policy, "Pendulum-v1", episodes=2)
    ds: uada.Dataset = uada.Dataset.from_file(data)
    return {"q": float(q1.mean() + q2.mean()), "var": float(var.mean() + eps.mean()), "score": res["normalized_score"], "rows": ds.table.num_rows}
