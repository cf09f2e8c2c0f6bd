"""hyperparams/sac.yml (rl-zoo3) lists every ID with the benchmark's SAC settings where
stock SB3 SAC can express them: it cannot drift from SACConfig's defaults."""

from __future__ import annotations

from pathlib import Path

import yaml

import confounded_envs
from confounded_envs.benchmark.config import SACConfig

ZOO = Path(__file__).parents[1] / "hyperparams" / "sac.yml"


def test_every_id_has_the_paper_settings_stock_sac_can_express():
    conf = yaml.safe_load(ZOO.read_text())
    assert set(conf) - {"default"} == set(confounded_envs.ENV_IDS)
    sac = SACConfig()
    for env_id in confounded_envs.ENV_IDS:
        h = conf[env_id]
        assert h["learning_rate"] == sac.policy_lr  # one lr: the actor's (the header says)
        for key in ("batch_size", "ent_coef", "gamma", "tau", "train_freq", "gradient_steps",
                    "buffer_size", "learning_starts"):  # fmt: skip
            assert h[key] == getattr(sac, key), (env_id, key)
        assert h["policy_kwargs"] == f"dict(net_arch={sac.net_arch})"
