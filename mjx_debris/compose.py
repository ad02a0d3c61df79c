"""The composition: the paper's core (env, training) with the guidance a config asks for (not in the paper): the
safety filter `planner.shield` with env.shield, the teacher `planner.TEACHERS[train.task2_teacher]` with
train.task2_demo_epochs or td3.imitate_planner. run, eval and the scripts build their envs and tasks here; the
core never imports the planner."""

from __future__ import annotations

import jax

from mjx_debris import env as env_lib
from mjx_debris import planner, training
from mjx_debris.config import Config
from mjx_debris.model import Robot


def make_env(robot: Robot, cfg: Config, task: int) -> env_lib.Env:
    """`env.make_env` of the config's env, with the shield where env.shield asks for it."""
    return env_lib.make_env(robot, cfg.env, cfg.controller, task, planner.shield)


def make_task(cfg: Config, robot: Robot, task: int, mesh: jax.sharding.Mesh | None = None) -> training.Task:
    """`training.Task` with the shield and the teacher the config names."""
    return training.Task(cfg, robot, task, mesh, action_filter=planner.shield,
                         teacher=planner.TEACHERS[cfg.train.task2_teacher])
