"""Guided chunk time against base chunk time: the shipped policy and world model, the same
start states, one process, one thread.

    python benchmarks/guidance_overhead.py [--policy ...] [--wm ...]

Start states are taken from the shipped demonstrations' validation split.
"""

import argparse

import numpy as np
import torch

import stl
from diffsim_guide.guidance import GuidanceConfig, Objective, Sampler
from diffsim_guide.policy import DiffusionPolicy
from eval.backends import make_can_dynamics
from eval.dataset import load_arrays


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--policy", default="checkpoints/policy.pt")
    p.add_argument("--wm", default="checkpoints/wm.pt")
    p.add_argument("--data", default="data/can_arrays.npz")
    p.add_argument("--spec", default="G(can_tilt_deg < 5)")
    p.add_argument("--chunks", type=int, default=30)
    args = p.parse_args()
    torch.set_num_threads(1)
    policy = DiffusionPolicy.load(args.policy)
    dyn = make_can_dynamics("learned", args.wm)
    phi = stl.parse(args.spec)
    obs, _, states = load_arrays(args.data, "valid")
    rng = np.random.default_rng(0)
    picks = [(e, int(rng.integers(1, len(obs[e])))) for e in rng.integers(0, len(obs), args.chunks)]
    configs = {"base": None, "guided (all steps)": GuidanceConfig(),
               "guided (last 10, 5 final; default)": GuidanceConfig(last_k=10), "guided (last 4 steps, 2 final)": GuidanceConfig(last_k=4, final_steps=2),
               "guided (last 1 step, 1 final)": GuidanceConfig(last_k=1, final_steps=1), "rank (N=16)": GuidanceConfig()}
    times = {}
    for name, cfg in configs.items():
        kind = name.split(" ")[0]
        s = Sampler(policy, kind, Objective(policy, dyn, phi, cfg) if cfg else None, cfg)
        ms, share = [], []
        for e, t in picks:
            o = torch.as_tensor(obs[e][t - 1:t + 1], dtype=torch.float32)
            start = torch.as_tensor(states[e][t], dtype=torch.float32)
            _, rec = s.sample(o, start, torch.Generator().manual_seed(t))
            ms.append(rec.chunk_ms)
            share.append(rec.guidance_ms)
        times[name] = (np.mean(ms), np.sum(share) / np.sum(ms))
    base = times["base"][0]
    steps = policy.config.num_train_timesteps if policy.config.sampler == "ddpm" else policy.config.num_inference_steps
    print(f"policy {args.policy} ({policy.config.denoiser}, {policy.config.sampler}-{steps}), "
          f"world model {args.wm}, {args.chunks} chunks, one thread")
    for name, (ms, share) in times.items():
        print(f"{name:36s} {ms:8.1f} ms per chunk  x{ms / base:5.2f} of base  (guidance share {100 * share:4.1f}%)")


if __name__ == "__main__":
    main()
