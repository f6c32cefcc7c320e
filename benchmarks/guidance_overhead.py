"""Guided chunk time against base chunk time: the shipped policy and world model, the same
start states, one process, one thread.

    python benchmarks/guidance_overhead.py [--policy ...] [--wm ...]

Start states are taken from the shipped demonstrations' validation split.
"""

import argparse

import numpy as np
import torch

import stl
from diffsim_guide.checkpoint import load_policy
from diffsim_guide.dynamics import make_dynamics
from diffsim_guide.guidance import Objective, Sampler
from diffsim_guide.types import GuidanceConfig
from eval.tasks.can import TASK
from eval.tasks.robomimic import episode_arrays, load_arrays, read_dataset


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--policy", default="checkpoints/policy.pt")
    p.add_argument("--wm", default="checkpoints/wm.pt")
    p.add_argument("--data", default="data/can_valid.hdf5",
                   help="the validation demonstrations whose states start the chunks (an arrays .npz: its valid split)")
    p.add_argument("--spec", default="G(can_tilt_deg < 5)")
    p.add_argument("--chunks", type=int, default=30)
    args = p.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    dyn = make_dynamics("learned", TASK, wm=args.wm)
    phi = stl.parse(args.spec)
    if args.data.endswith(".npz"):
        obs, _, states = load_arrays(args.data, "valid")
    else:
        obs, _, states = episode_arrays(read_dataset(args.data, TASK.state_layout)[0], TASK.obs_keys, TASK.state_layout)
    rng = np.random.default_rng(0)
    picks = [(e, int(rng.integers(1, len(obs[e])))) for e in rng.integers(0, len(obs), args.chunks)]
    frozen = TASK.frozen_action_dims
    configs = {"base": None, "guided (all steps)": GuidanceConfig(last_k=None, frozen_dims=frozen),
               "guided (last 10, 5 final; default)": GuidanceConfig(frozen_dims=frozen),
               "guided (default, no decline)": GuidanceConfig(decline=False, frozen_dims=frozen),
               "guided (last 4 steps, 2 final)": GuidanceConfig(last_k=4, final_steps=2, frozen_dims=frozen),
               "guided (last 1 step, 1 final)": GuidanceConfig(last_k=1, final_steps=1, frozen_dims=frozen),
               "rank (N=16)": GuidanceConfig(frozen_dims=frozen)}
    samplers = {}
    for name, cfg in configs.items():
        kind = name.split(" ")[0]
        scales = {sig.name: sig.scale for sig in TASK.signal_table}
        samplers[name] = Sampler(policy, kind, Objective(policy, dyn, phi, cfg, scales) if cfg else None, cfg)
    ms = {name: [] for name in configs}
    spent = {name: [] for name in configs}
    # Interleaved: every start state runs through every method before the next one, so that a
    # slow spell of this shared machine costs all methods alike; the first state warms up.
    for i, (e, t) in enumerate([picks[0]] + picks):
        o = torch.as_tensor(obs[e][t - 1:t + 1], dtype=torch.float32)
        start = torch.as_tensor(states[e][t], dtype=torch.float32)
        for name, s in samplers.items():
            _, rec = s.sample(o, start, torch.Generator().manual_seed(t))
            if i > 0:
                ms[name].append(rec.chunk_ms)
                spent[name].append(rec.guidance_ms)
    times = {name: (np.mean(ms[name]), np.median(ms[name]), np.sum(spent[name]) / np.sum(ms[name])) for name in configs}
    base, base_median = times["base"][:2]
    steps = policy.config.num_train_timesteps if policy.config.sampler == "ddpm" else policy.config.num_inference_steps
    print(f"policy {args.policy} ({policy.config.denoiser}, {policy.config.sampler}-{steps}), "
          f"world model {args.wm}, {args.chunks} chunks, one thread, methods interleaved")
    for name, (mean, median, share) in times.items():
        print(f"{name:36s} {mean:8.1f} ms per chunk  x{mean / base:5.2f} of base  (median {median:6.1f} ms, "
              f"x{median / base_median:5.2f}; guidance share {100 * share:4.1f}%)")


if __name__ == "__main__":
    main()
