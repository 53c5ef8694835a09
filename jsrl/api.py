"""The library's public names in one place: ``from jsrl.api import make_env, make_agent, make_train, ...``.

A script that trains without the CLI needs a task (:func:`make_env`), an agent (:func:`make_agent`,
or a ``make_*`` factory of ``jsrl.agents``), the loop's settings (:class:`LoopConfig`) and
:func:`make_train`; ``examples/train_point_hazard.py`` is one, end to end.
"""

from __future__ import annotations

from jsrl.agents.base import Agent, Spec
from jsrl.agents.sac import NetConfig
from jsrl.envs import make_env
from jsrl.train.loop import LoopConfig, Trainer, TrainState, empty_buffers, make_train

__all__ = ["Agent", "LoopConfig", "NetConfig", "Spec", "TrainState", "Trainer", "empty_buffers", "make_agent",
           "make_env", "make_train"]


def make_agent(algo: str, env, net: NetConfig | None = None) -> Agent:
    """The registered algorithm ``algo`` (``python -m jsrl.run --help`` lists them) for ``env``,
    with networks ``net`` (default :class:`NetConfig`); its default hyperparameters are ``agent.hparams``."""
    from jsrl.config import ALGOS

    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from: {', '.join(sorted(ALGOS))}")
    return ALGOS[algo][0](net or NetConfig(), Spec(env.observation_size, env.action_size))
