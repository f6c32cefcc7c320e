"""What the simulator's judge costs a chunk, against the base chunk: the shipped policy and world
model, MuJoCo's C engine judging, on the live states of Can episodes, one process, one torch
thread and one engine thread, every method timed on the same state, interleaved.

    python benchmarks/judge_overhead.py [--episodes 2] [--judge-samples 1 2 4] [--judge-always 4]

The episodes follow the base policy; at each chunk start every method samples a chunk from the
same observation (base; guidance by the learned model; guidance judged by the simulator with K
candidates). "judged K" runs the judge at the task's contact states only (``--judge-during
contact``), so it costs the judged chunk at those and the learned chunk elsewhere, in the share
of contact chunks seen here; "judged always K" (``--judge-during always``) judges every chunk.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from eval import threads

threads.environ()


def main():
    from diffsim_guide.guidance import Request
    from eval.config import EvalConfig
    from eval.runner import Runner
    from eval.tasks.can import TASK

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--first-seed", type=int, default=10000000050)
    p.add_argument("--judge-samples", type=int, nargs="+", default=[1, 2, 4], help="K of the judge at contact")
    p.add_argument("--judge-always", type=int, nargs="*", default=[4], help="K of the judge at every chunk")
    args = p.parse_args()
    threads.torch_threads(1)
    base_cfg = EvalConfig(task="can", policy=TASK.default_policy, wm=TASK.default_wm, spec=TASK.default_spec)
    base_cfg.sim.threads = 1
    runners = {"base": Runner(TASK, base_cfg), "guided-learned": Runner(TASK, base_cfg)}
    for k in args.judge_samples:
        g = replace(base_cfg.guidance, final_steps=0, judge_samples=k, judge_during="contact")
        runners[f"judged K={k}"] = Runner(TASK, replace(base_cfg, guidance=g))
    for k in args.judge_always:
        g = replace(base_cfg.guidance, final_steps=0, judge_samples=k, judge_during="always")
        runners[f"judged always K={k}"] = Runner(TASK, replace(base_cfg, guidance=g))
    methods = {"base": "base", "guided-learned": "guided-learned",
               **{name: "guided-learned+mujoco" for name in runners if name.startswith("judged")}}
    samplers = {name: runners[name].sampler(m) for name, m in methods.items()}
    env = runners["base"].env
    pol = runners["base"].policy
    ms = {name: [] for name in methods}
    contact_ms = {name: [] for name in methods}
    contact, chunks = 0, 0
    for e in range(args.episodes):
        seed = args.first_seed + e
        state = env.reset(seed)
        for _, dyn, refine, _ in samplers.values():
            for backend in (dyn, refine):
                if backend is not None:
                    backend.begin_episode(env)
        keys = pol.config.obs_keys
        obs_now = lambda: np.concatenate([np.asarray(env.obs()[k]) for k in keys])  # noqa: E731
        hist = [obs_now()] * pol.config.obs_horizon
        if e == 0:  # untimed: every sampler once, every judge too (its engine's first use compiles)
            obs = torch.as_tensor(np.stack(hist[-pol.config.obs_horizon:]), dtype=torch.float32)
            for sampler, dyn, refine, _ in samplers.values():
                sampler.sample_many([Request(obs, torch.Generator().manual_seed(0), dyn.start(env) if dyn else None,
                                             None, refine.start(env) if refine else None)])
        for t in range(0, TASK.horizon_steps, pol.config.n_action_steps):
            obs = torch.as_tensor(np.stack(hist[-pol.config.obs_horizon:]), dtype=torch.float32)
            at_contact = bool(TASK.contact(np.asarray(state)[None])[0])
            contact += at_contact
            chunks += 1
            chunk = None
            for name, (sampler, dyn, refine, _) in samplers.items():
                t0 = time.perf_counter()
                judged = refine is not None and (at_contact or name.startswith("judged always"))
                if refine is not None and not judged:  # the judged method's plain chunk: the learned one
                    sampler, refine = samplers["guided-learned"][0], None
                req = Request(obs, torch.Generator().manual_seed(seed * 1000 + t), dyn.start(env) if dyn else None,
                              None, refine.start(env) if judged else None)
                out, _ = sampler.sample_many([req])[0]
                dt = 1000 * (time.perf_counter() - t0)
                ms[name].append(dt)
                if at_contact:
                    contact_ms[name].append(dt)
                if name == "base":
                    chunk = out
            done = False
            for action in chunk[: pol.config.n_action_steps].numpy():
                state, ok = env.step(action)
                hist.append(obs_now())
                done = done or ok
            if done:
                break
    base = np.mean(ms["base"])
    print(f"{args.episodes} Can episodes following the base policy, {chunks} chunk starts, {contact} at contact; "
          "one torch thread, one engine thread")
    for name in methods:
        m, c = np.mean(ms[name]), np.mean(contact_ms[name]) if contact_ms[name] else float("nan")
        print(f"{name:22s} {m:7.1f} ms a chunk (x {m / base:4.2f} of base); at contact {c:7.1f} ms "
              f"(x {c / np.mean(contact_ms['base']):4.2f})")


if __name__ == "__main__":
    main()
