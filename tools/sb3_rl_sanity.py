"""Stable-Baselines3 on the two tasks of `catheter bench rl-sanity`, with rl-baselines3-zoo's
hyperparameters: DQN on CartPole-v1 (50k steps) and TD3 on Pendulum-v1 (20k steps). Prints one
JSON line last: wall seconds and mean return over 20 deterministic episodes for each.

Run by `catheter bench rl-sanity --sb3 PYTHON` right after its own runs, so the ratio comes
from one run on one machine. Needs `pip install stable-baselines3 gymnasium`.
"""
import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DQN, TD3
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise

torch.set_num_threads(2)
seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 1
only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv else ["cartpole", "pendulum"]
out = {"sb3": __import__("stable_baselines3").__version__}

if "cartpole" in only:
    env = gym.make("CartPole-v1")
    t = time.time()
    model = DQN(
        "MlpPolicy", env, learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000, gamma=0.99,
        target_update_interval=10, train_freq=256, gradient_steps=128, exploration_fraction=0.16, exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[256, 256]), seed=seed, verbose=0,
    )
    model.learn(50_000)
    wall = time.time() - t
    ret, _ = evaluate_policy(model, gym.make("CartPole-v1"), n_eval_episodes=20, deterministic=True)
    out["cartpole_dqn"] = {"wall_s": wall, "mean_return": float(ret), "steps": 50_000}

if "pendulum" in only:
    env = gym.make("Pendulum-v1")
    n = env.action_space.shape[0]
    t = time.time()
    model = TD3(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=200_000, learning_starts=10_000, gamma=0.98,
        action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)), policy_kwargs=dict(net_arch=[400, 300]), seed=seed, verbose=0,
    )
    model.learn(20_000)
    wall = time.time() - t
    ret, _ = evaluate_policy(model, gym.make("Pendulum-v1"), n_eval_episodes=20, deterministic=True)
    out["pendulum_td3"] = {"wall_s": wall, "mean_return": float(ret), "steps": 20_000}

print(json.dumps(out))
