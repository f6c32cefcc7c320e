"""Time per action chunk of the shipped policy on this CPU: DDPM-100 against DDIM-16.

    python benchmarks/policy_chunk.py [--policy checkpoints/policy.pt]
"""

import argparse
import time

import torch

from diffsim_guide.checkpoint import load_policy


def chunk_ms(policy, sampler, steps, repeat):
    obs = torch.zeros(policy.config.obs_horizon, policy.config.obs_dim)
    g = torch.Generator().manual_seed(0)
    policy.sample(obs, generator=g, sampler=sampler, num_inference_steps=steps)
    t = time.perf_counter()
    for _ in range(repeat):
        policy.sample(obs, generator=g, sampler=sampler, num_inference_steps=steps)
    return 1000 * (time.perf_counter() - t) / repeat


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--policy", default="checkpoints/policy.pt")
    p.add_argument("--repeat", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    ddpm = chunk_ms(policy, "ddpm", None, max(3, args.repeat // 5))
    ddim = chunk_ms(policy, "ddim", 16, args.repeat)
    print(f"policy {args.policy}: denoiser {policy.config.denoiser}, one thread")
    print(f"DDPM-100: {ddpm:8.1f} ms per chunk")
    print(f"DDIM-16 : {ddim:8.1f} ms per chunk")
    print(f"ratio DDPM-100 / DDIM-16: {ddpm / ddim:.1f}x")


if __name__ == "__main__":
    main()
