"""Evaluation episodes of any ``Task``, per method and dynamics backend.

A *method* is one of ``base``, ``rank-<dynamics>``, ``guided-<dynamics>`` (for example
``guided-learned``, ``guided-mujoco``). Each finished episode is appended as one JSON line
to ``episodes.jsonl``; ``resume`` skips the (method, seed) pairs already there, so an
interrupted run loses at most the episodes in progress. The runner knows a task only through
the ``Task`` protocol (``diffsim_guide.types``), and backends only through the registry.
"""

from __future__ import annotations

import collections
import json
import logging
import multiprocessing as mp
import os
import queue
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from diffsim_guide import jsonio
from diffsim_guide.types import SetupError, Task
from eval.config import CONFIG_VERSION, EvalConfig, differences, flat_fields, stored_config
from eval.store import OutLock, compact, done_jobs, drop_torn_line, exists, packed, read_episodes, unpack

log = logging.getLogger(__name__)


def parse_method(method: str) -> tuple[str, str | None]:
    """'base' -> ('base', None); 'guided-learned' -> ('guided', 'learned');
    'guided-learned+warp' -> ('guided', 'learned+warp') (see ``split_dynamics``)."""
    if method == "base":
        return "base", None
    kind, _, dyn = method.partition("-")
    if kind not in ("rank", "guided") or not dyn:
        raise ValueError(f"unknown method {method!r}: use base, rank-<dynamics> or guided-<dynamics>[+<dynamics>]")
    guide, refine = split_dynamics(dyn)
    if refine is not None and (kind != "guided" or not guide or refine == guide):
        raise ValueError(f"unknown method {method!r}: guided-<dynamics>+<other dynamics> guides the denoising steps by "
                         "the first and takes the final ascent and the do-no-harm check by the second")
    return kind, dyn


def split_dynamics(dyn: str) -> tuple[str, str | None]:
    """'learned' -> ('learned', None); 'learned+warp' -> ('learned', 'warp'): the denoising steps
    guided by the first backend, the final ascent steps and the do-no-harm comparison by the
    second (the simulator's true gradient where it counts, at the cost of one or a few gradients
    a chunk instead of one per guided reverse step)."""
    guide, _, refine = dyn.partition("+")
    return guide, refine or None


class Runner:
    """Holds one environment, the policy and the dynamics backends of one process."""

    def __init__(self, task: Task, config: EvalConfig):
        import stl
        from diffsim_guide.checkpoint import load_policy

        self.task, self.config = task, config
        overrides = {"sampler": config.sampler} if config.sampler else {}
        self.policy = load_policy(config.policy, expect={"action_dim": task.action_dim}, **overrides)
        self.formula = stl.parse(config.spec)
        if config.guide_during != "always" and config.guide_during not in task.phases:
            raise ValueError(f"guide_during must be 'always' or one of the task's phases {task.phases}, "
                             f"got {config.guide_during!r}")
        self.scales = {s.name: s.scale for s in task.signal_table}  # robustness is counted in these
        self.scored = {text: stl.parse(text) for text in dict.fromkeys((config.spec, *config.score))}
        self.env = task.make_env()
        self.envs = [self.env]  # one per lockstep slot
        self._dynamics: dict = {}

    def scores(self, states: np.ndarray, success_at: int | None) -> dict:
        """formula text -> its scores (``eval.scoring``) on the executed states, for the run's
        formula and every formula in ``config.score``."""
        from eval.scoring import score_episode

        sig = self.task.signals(states)
        c = self.policy.config
        return {text: score_episode(phi, sig, success_at, c.n_action_steps, c.horizon, self.scales,
                                    after_success=self.task.span_after_success)
                for text, phi in self.scored.items()}

    def dynamics(self, name: str):
        from diffsim_guide.dynamics import make_dynamics

        if name not in self._dynamics:
            self._dynamics[name] = make_dynamics(name, self.task, wm=self.config.wm, sim=self.config.sim)
        return self._dynamics[name]

    def sampler(self, method: str):
        """(the method's Sampler, its dynamics, the refining dynamics or None, and the Sampler of the
        chunks the refining dynamics does not judge: guided by the first alone; None where every
        guided chunk is judged)."""
        from diffsim_guide.guidance import Objective, Sampler

        kind, dyn = parse_method(method)
        if kind == "base":
            return Sampler(self.policy, "base"), None, None, None
        guide, refine = split_dynamics(dyn)
        g = self.config.guidance
        d = self.dynamics(guide)
        r = self.dynamics(refine) if refine else None
        objective = lambda backend: Objective(self.policy, backend, self.formula, g, self.scales,  # noqa: E731
                                              self.task.progress)
        plain = Sampler(self.policy, kind, objective(d), g) if r is not None and g.judge_during != "always" else None
        return Sampler(self.policy, kind, objective(d), g, refine=objective(r) if r else None), d, r, plain

    def slot_env(self, slot: int):
        """The environment of lockstep slot ``slot`` (slot 0 is ``self.env``)."""
        while len(self.envs) <= slot:
            self.envs.append(self.task.make_env())
        return self.envs[slot]

    def run(self, method: str, seed: int) -> dict:
        return self.run_many(method, [seed])[0]

    def run_many(self, method: str, seeds: list[int], on_step=None) -> list[dict]:
        """The episodes of ``seeds`` in lockstep, one environment each: at every chunk boundary
        the episodes that need a chunk are sampled in one batch (``Sampler.sample_many``). Each
        episode draws from its own generator, so a seed gives the same episode, up to the
        batched arithmetic's rounding, whichever episodes share its batch. An episode that
        fails gives its error and the others go on; a failed batch fails its episodes.

        ``on_step(seed, env, t)``: called with each episode's live environment after its reset
        (t = 0) and after every action (t = 1, 2, ...), to read it, never to change it (the
        videos of ``eval.render``)."""
        from diffsim_guide.guidance import Sampler

        sampler, dyn, refine, plain = self.sampler(method)
        samplers = {"guided": sampler, "base": Sampler(self.policy, "base"), "plain": plain}
        episodes = {i: self._episode(method, seed, self.slot_env(i), dyn, refine,
                                     None if on_step is None else (lambda env, t, seed=seed: on_step(seed, env, t)))
                    for i, seed in enumerate(seeds)}
        pending = {}  # slot -> (its episode's Request, its sampler: 'guided', 'plain' or 'base')
        out: list[dict | None] = [None] * len(seeds)

        def end(i, record):
            out[i] = record
            del episodes[i]
            pending.pop(i, None)

        def advance(i, reply=None):  # send(None) starts a fresh coroutine
            try:
                pending[i] = episodes[i].send(reply)
            except StopIteration as e:
                end(i, e.value)
            except Exception as e:  # noqa: BLE001 - one bad episode must not lose the others
                log.exception("episode %s seed %d failed", method, seeds[i])
                end(i, _failed(method, seeds[i], e))

        for i in list(episodes):
            advance(i)
        while pending:
            for mode, s in samplers.items():
                slots = [i for i, (_, m) in pending.items() if m == mode]
                if not slots:
                    continue
                try:
                    replies = s.sample_many([pending[i][0] for i in slots])
                except Exception as e:  # noqa: BLE001
                    log.exception("a batch of %s failed", method)
                    for i in slots:
                        end(i, _failed(method, seeds[i], e))
                    continue
                for i, reply in zip(slots, replies):
                    advance(i, reply)
        return out

    def _episode(self, method: str, seed: int, env, dyn, refine=None, on_step=None):
        """One episode as a coroutine: it yields ``(Request, sampler)`` at every chunk boundary
        (the sampler: 'guided', 'plain' for a guided chunk the refining dynamics does not judge, or
        'base'), is sent ``(chunk, record)`` back, and returns the episode's record. ``refine``: the
        method's second dynamics (``split_dynamics``), started beside the first; with
        ``judge_during='contact'`` it judges only the chunks that start at a contact state of the
        task (``Task.contact``). ``on_step(env, t)``: ``run_many``'s, for this episode."""
        from diffsim_guide.guidance import Request

        cfg, task = self.config, self.task
        pol = self.policy
        keys = pol.config.obs_keys
        gen = torch.Generator().manual_seed(seed)
        state = env.reset(seed)
        if on_step is not None:
            on_step(env, 0)
        for backend in (dyn, refine):
            if backend is not None:
                backend.begin_episode(env)
        policy_obs = lambda: np.concatenate([np.asarray(env.obs()[k]) for k in keys])  # noqa: E731
        obs_hist = [policy_obs()] * pol.config.obs_horizon
        states, chunks, queue, executed = [state], [], [], []
        noisy = [j for j in range(task.action_dim) if j not in task.frozen_action_dims]
        success_at = None
        conflict_at, declined_in_a_row = None, 0  # cfg.conflict_after: the episode stops guiding
        episode_anchor = cfg.guidance.anchor == "episode"
        t0, env_s = time.perf_counter(), 0.0
        horizon = cfg.horizon_steps or task.horizon_steps
        for t in range(horizon):
            if not queue:
                obs = torch.as_tensor(np.stack(obs_hist[-pol.config.obs_horizon:]), dtype=torch.float32)
                active = dyn is not None and conflict_at is None and (
                    cfg.guide_during == "always" or env.in_phase(cfg.guide_during))
                start = dyn.start(env) if active else None
                history = None
                if active and episode_anchor:  # the executed trace s_0 .. s_t, without gradient
                    history = {k: torch.as_tensor(v, dtype=torch.float32)
                               for k, v in task.signals(np.array(states)).items() if k in self.formula.signals}
                judged = active and refine is not None and (
                    cfg.guidance.judge_during == "always" or bool(task.contact(np.asarray(state)[None])[0]))
                refine_start = refine.start(env) if judged else None
                mode = "base" if not active else "guided" if judged or refine is None else "plain"
                chunk, rec = yield Request(obs, gen, start, history, refine_start, horizon - t), mode
                queue = list(chunk[: pol.config.n_action_steps].numpy())
                declined_in_a_row = declined_in_a_row + 1 if rec.declined_progress else 0
                if cfg.conflict_after is not None and declined_in_a_row >= cfg.conflict_after:
                    conflict_at = t  # the wish keeps asking what the task cannot give: the policy's own from here
                chunks.append({"t": t, "guided": active, **({"judged": judged} if refine is not None else {}),
                               **rec.as_dict()})
            action = queue.pop(0)
            if cfg.action_noise > 0:
                action = np.array(action, copy=True)
                noise = torch.randn(len(noisy), generator=gen).numpy() * cfg.action_noise
                action[noisy] = np.clip(action[noisy] + noise, -1.0, 1.0)
            executed.append(np.asarray(action, np.float32))
            ts = time.perf_counter()
            state, ok = env.step(action)
            env_s += time.perf_counter() - ts
            _count_step()
            states.append(state)
            if on_step is not None:
                on_step(env, t + 1)
            obs_hist.append(policy_obs())
            if ok and success_at is None:
                success_at = t
            if success_at is not None and t >= success_at + task.steps_after_success:
                break
        recorded = {"states": np.array(states[:-1], np.float32), "actions": np.array(executed)} if cfg.record else {}
        return {
            "method": method, "seed": seed, "success": success_at is not None, "success_step": success_at,
            "steps": len(states) - 1, **task.episode_metrics(np.array(states), env),
            "chunk_ms": float(np.mean([c["chunk_ms"] for c in chunks])),
            "guidance_ms": float(np.mean([c["guidance_ms"] for c in chunks])),
            "skipped_nonfinite": int(sum(c["skipped_nonfinite"] for c in chunks)),
            "declined": int(sum(c["declined"] for c in chunks)),
            "declined_progress": int(sum(c["declined_progress"] for c in chunks)),
            "conflict_step": conflict_at,
            "budgeted": int(sum(c["budgeted"] for c in chunks)),
            "scores": self.scores(np.array(states), success_at),
            "wall_s": round(time.perf_counter() - t0, 2),  # in lockstep: while the whole group ran
            "env_step_s": round(env_s, 3),  # the environment's own steps: the floor of the episode's cost
            "first_actions": executed[: pol.config.n_action_steps],  # the first chunk's: compares lockstep runs
            "chunks": chunks,
            **recorded,
        }


_runner: Runner | None = None


_steps = None  # this process's share of the run's step counter (``_init``; a multiprocessing Value)


def _init(task: Task, config: EvalConfig, steps=None):
    """A worker's setup (a process of the pool, a Ray actor, or this process): its threads
    (``eval/threads.py``: one torch thread a process), then its Runner; ``steps``: the run's
    counter of environment steps, which every episode adds to (the progress bar reads it)."""
    global _runner, _steps
    from eval import threads

    threads.environ()
    threads.torch_threads(1)
    _runner = Runner(task, config)
    _steps = steps


def _count_step() -> None:
    if _steps is not None:
        with _steps.get_lock():
            _steps.value += 1


def _failed(method: str, seed: int, e: Exception) -> dict:
    """The record of an episode that failed with ``e``."""
    return {"method": method, "seed": seed, "error": f"{type(e).__name__}: {e}"}


def _run(job) -> list[dict]:
    """A job is (method, seeds): one episode, or a lockstep group."""
    method, seeds = job
    try:
        return [_runner.run(method, seeds[0])] if len(seeds) == 1 else _runner.run_many(method, list(seeds))
    except Exception as e:  # one bad episode must not lose the others
        log.exception("episodes %s seeds %s failed", method, seeds)
        return [_failed(method, s, e) for s in seeds]


def run_evaluation(task: Task, config: EvalConfig, methods: list[str], seeds: list[int], out_dir, workers: int = 1,
                   resume: bool = False, ray_address: str | None = None, time_limit: float | None = None,
                   setup: dict | None = None, lockstep: int = 1) -> list[dict]:
    """Run every (method, seed) not yet in ``out_dir/episodes.jsonl``; returns all episodes.

    ``workers > 1``: that many local processes. ``ray_address``: Ray actors instead ('local'
    starts Ray on this machine, 'auto' joins the running cluster, or ``ray://host:port``),
    ``workers`` of them, or one per CPU of the cluster when ``workers`` is 1. The episodes do
    not depend on where they ran: each is seeded by its own seed. ``time_limit`` (seconds):
    no episode starts after it; those running finish, and ``resume`` continues later. Jobs
    start in order (every seed of the first method, then the next method's), so that a cut run
    holds a prefix of the seeds. ``setup``: what else ``setup.json`` records (commit, checkpoints'
    sha256), beside the whole configuration, the methods and the seeds. ``lockstep``: each job is
    that many consecutive seeds of one method, run together in one process (``Runner.run_many``);
    an interruption then loses at most the groups in flight."""
    if lockstep < 1:
        raise ValueError(f"lockstep must be at least 1, got {lockstep}")
    out_dir = Path(out_dir)
    path = out_dir / "episodes.jsonl"
    if exists(path) and not resume:
        raise FileExistsError(f"{path} exists: pass --resume to continue it, or choose another --out")
    for m in methods:
        parse_method(m)  # refused before anything is written
    record = {"config_version": CONFIG_VERSION, "config": asdict(config), "methods": methods, "seeds": seeds,
              "progress": task.progress_definition, **(setup or {}), "lockstep": lockstep}
    old = _stored_setup(out_dir) if resume and exists(path) else None
    if old is not None:
        check_resume(old, record, out_dir / "setup.json")
    if ray_address is not None:
        _import_ray()  # before anything is written: a failed start leaves nothing behind
    out_dir.mkdir(parents=True, exist_ok=True)
    with OutLock(out_dir):  # one run a folder at a time
        drop_torn_line(path)
        done = done_jobs(path)
        todo = [(m, [s for s in seeds if (m, s) not in done]) for m in methods]
        jobs = [(m, tuple(left[i:i + lockstep])) for m, left in todo for i in range(0, len(left), lockstep)]
        if not jobs:  # every episode is there: nothing is run, nothing written
            return read_episodes(path)
        if not path.exists() and packed(path).exists():
            unpack(path)
        n_todo = sum(len(group) for _, group in jobs)
        workers = max(1, min(workers, len(jobs)))  # no more processes than jobs
        if old is None:
            (out_dir / "setup.json").write_text(jsonio.dumps(record, indent=1))
        else:  # a resumed run keeps where it first ran, and records where each resume ran
            _record_resume(out_dir / "setup.json", old, record)
        deadline = None if time_limit is None else _clock() + time_limit
        bar = tqdm(total=len(methods) * len(seeds), initial=len(methods) * len(seeds) - n_todo, desc="eval", unit="ep",
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} ep [{elapsed}{postfix}]")
        steps = mp.get_context("spawn").Value("q", 0) if ray_address is None else None
        progress = _StepProgress(bar, steps, n_todo, [e["steps"] for e in read_episodes(path) if "steps" in e], task.horizon_steps)
        with open(path, "a") as f, progress:
            if ray_address is not None:
                results = _ray_results((task, config), jobs, ray_address, workers, deadline)
            elif workers > 1:
                results = _pool_results((task, config, steps), jobs, workers, deadline)
            else:
                results = _local_results((task, config, steps), jobs, deadline)
            written = 0
            for group in results:  # every job started yields its episodes (or their errors) once
                for r in group:
                    _write(f, {**r, "commit": record.get("commit")}, bar)
                    progress.finished(r)
                    written += 1
        bar.close()
        if written < n_todo:
            tqdm.write(f"time limit of {time_limit:.0f} s reached: {n_todo - written} episodes not started "
                       "(run again with --resume to continue)")
        return read_episodes(path)


_clock = time.monotonic  # the time limit's clock (tests replace it)


class _StepProgress:
    """The progress bar's honest part: the environment steps every process has taken (a lockstep
    group reports its episodes only when the whole group ends), and the time left from their rate
    over the last minute (``step_rate``: the method running now, where base's fast episodes come
    first), as a range (``steps_left``): the episodes left at the mean length of those finished, and
    at the task's horizon (the short episodes of a lockstep group finish first, so the mean runs
    low). Updated by a thread once a second while the run goes."""

    def __init__(self, bar, steps, episodes: int, lengths: list, horizon: int):
        import threading

        self.bar, self.steps, self.episodes = bar, steps, episodes
        self.lengths, self.horizon = list(lengths), horizon
        self.finished_n, self.finished_steps = 0, 0  # this run's finished episodes and their steps
        self.t0, self.done, self.last = time.monotonic(), threading.Event(), ""
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        if self.steps is not None and self.episodes:
            self.thread.start()
        return self

    def __exit__(self, *exc):
        self.done.set()
        if self.thread.is_alive():
            self.thread.join()
        return False

    def finished(self, record: dict) -> None:
        if "steps" in record:
            self.lengths.append(record["steps"])
            self.finished_n, self.finished_steps = self.finished_n + 1, self.finished_steps + record["steps"]
        self.last = f"last {record['method']} seed {record['seed']}"

    def _loop(self):
        samples = collections.deque([(self.t0, 0)])
        while not self.done.wait(1.0):
            n = self.steps.value
            samples.append((time.monotonic(), n))
            per_episode = float(np.mean(self.lengths)) if self.lengths else float(self.horizon)
            lo, hi = steps_left(self.episodes - self.finished_n, n - self.finished_steps, per_episode, self.horizon)
            rate = step_rate(samples)
            eta = "?" if rate <= 0 else _duration(lo / rate, hi / rate)
            self.bar.set_postfix_str(f"{n:,} steps, about {eta} left{', ' + self.last if self.last else ''}", refresh=True)


def steps_left(unfinished: int, their_steps: int, mean_length: float, horizon: int) -> tuple[float, float]:
    """The steps the ``unfinished`` episodes have still to take, having taken ``their_steps``: at
    least as many as at the finished episodes' ``mean_length`` (where they have not passed it),
    at most as many as at the task's ``horizon``."""
    hi = max(0.0, unfinished * horizon - their_steps)
    return min(max(0.0, unfinished * mean_length - their_steps), hi), hi


def _duration(lo_s: float, hi_s: float) -> str:
    """'40 s-3 min', '5-12 min': a range of seconds in the larger unit of its ends."""
    if hi_s < 120:
        return f"{lo_s:.0f}-{hi_s:.0f} s" if round(lo_s) != round(hi_s) else f"{hi_s:.0f} s"
    lo = f"{lo_s:.0f} s" if lo_s < 120 else f"{lo_s / 60:.0f}"
    return f"{hi_s / 60:.0f} min" if lo == f"{hi_s / 60:.0f}" else f"{lo}-{hi_s / 60:.0f} min"


def step_rate(samples, window_s: float = 60.0) -> float:
    """Steps a second over the last ``window_s`` of ``samples`` ((time, steps so far), oldest
    first; the older ones are dropped from it), from the first sample until that much has passed."""
    while len(samples) > 2 and samples[1][0] <= samples[-1][0] - window_s:
        samples.popleft()
    (t0, n0), (t1, n1) = samples[0], samples[-1]
    return (n1 - n0) / max(t1 - t0, 1e-9)


def _stored_setup(out_dir: Path) -> dict:
    """The setup.json of a run being resumed; refused (one line) when it is missing or unreadable,
    since the episodes beside it could then be of another formula or checkpoint."""
    where = out_dir / "setup.json"
    try:
        old = json.loads(where.read_text())
    except FileNotFoundError:
        raise ValueError(f"{out_dir} has episodes but no setup.json: it cannot be told what they ran, so it is "
                         "not resumed; choose another --out") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{where} is not readable JSON ({type(e).__name__}): not resumed; choose another --out") from None
    if not isinstance(old, dict):
        raise ValueError(f"{where} is not a run's setup: not resumed; choose another --out")
    return old


def _record_resume(where: Path, old: dict, new: dict) -> None:
    """Keep the first run's commit and environment in ``where``, take the new methods and seeds,
    and append where this resume ran; say in one line when its platform or packages differ."""
    from eval import provenance

    differences = provenance.compare(old.get("environment"), new["environment"]) if "environment" in new else []
    if differences:
        tqdm.write(f"resuming a run made elsewhere ({'; '.join(differences[:3])}"
                   f"{'; ...' if len(differences) > 3 else ''}): recorded in {where}", file=sys.stderr)
    resumes = old.get("resumes", []) + [{"commit": new.get("commit"), "environment": new.get("environment"),
                                         "differences": differences}]
    kept = {k: old[k] for k in ("commit", "environment") if k in old}
    where.write_text(jsonio.dumps({**new, **kept, "resumes": resumes}, indent=1))


def check_resume(old: dict, new: dict, where) -> None:
    """Refuse to continue a run with other settings: every configuration field, the checkpoints'
    sha256 and the lockstep group must match the stored ``setup.json`` (methods and seeds may grow;
    the commit may differ). A field the stored run lacks is read as what the run did before the
    field existed (``eval.config.ADDED_FIELDS``), not as today's default. Raises ValueError naming
    the fields that differ."""
    new = flat_fields(jsonio.finite(new))  # as JSON holds them: tuples as lists
    old = stored_config(flat_fields(jsonio.finite(old)), where)
    # the lockstep group is compared where the stored run recorded one; the task's progress measure
    # where the run read it (a run before version 4 read the task's earlier one)
    compared = ("sha256", "lockstep") if "lockstep" in old else ("sha256",)
    rule = old.get("config.guidance.progress_tol") is not None or new.get("config.guidance.progress_tol") is not None
    if "progress" in new and rule:
        old.setdefault("progress", "the task's progress before configuration version 4")
        compared += ("progress",)
    keys = sorted(k for k in set(old) | set(new) if k in compared or k.startswith("config."))
    diff = differences(old, new, keys)
    if diff:
        shown = "; ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in diff[:4])
        raise ValueError(f"--resume with other settings than {where} ({shown}{' ...' if len(diff) > 4 else ''}): "
                         "continue it with the same options, or choose another --out")


def _next_job(todo, deadline):
    """The next job of the iterator ``todo``, or None when none is left or the deadline passed."""
    return next(todo, None) if deadline is None or _clock() < deadline else None


def _local_results(setup: tuple, jobs: list, deadline):
    _init(*setup)
    todo = iter(jobs)
    while (job := _next_job(todo, deadline)) is not None:
        yield _run(job)


def _pool_results(setup: tuple, jobs: list, workers: int, deadline):
    """Yield each job's episode as a worker process finishes it, keeping ``workers`` jobs in
    flight and starting none after the deadline."""
    finished = queue.Queue()
    todo = iter(jobs)
    with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=setup) as pool:

        def start() -> bool:
            job = _next_job(todo, deadline)
            if job is not None:
                pool.apply_async(_run, (job,), callback=finished.put, error_callback=finished.put)
            return job is not None

        running = sum(start() for _ in range(workers))
        while running:
            r = finished.get()
            running -= 1
            if isinstance(r, BaseException):
                raise r
            running += start()
            yield r


def _import_ray():
    try:
        import ray
        from ray.util import ActorPool
    except ImportError as e:
        raise SetupError("the Ray backend needs ray: pip install -e '.[ray]'") from e
    return ray, ActorPool


def _ray_results(setup: tuple, jobs: list, address: str, workers: int, deadline=None):
    """Yield each job's episode as a Ray actor finishes it (each actor holds one Runner).

    On a cluster every node needs this package and its checkpoints at the same paths (an
    installed checkout, or Ray's ``runtime_env``)."""
    ray, ActorPool = _import_ray()
    if not jobs:
        return
    ray.init(address=None if address == "local" else address, ignore_reinit_error=True, log_to_driver=False)
    try:
        actor = ray.remote(num_cpus=1)(_RayWorker)
        n = min(workers if workers > 1 else max(1, int(ray.cluster_resources().get("CPU", 1))), len(jobs))
        pool = ActorPool([actor.remote(*setup) for _ in range(n)])
        todo = iter(jobs)

        def start():
            job = _next_job(todo, deadline)
            if job is not None:
                pool.submit(lambda a, j: a.run.remote(j), job)

        for _ in range(n):
            start()
        while pool.has_next():
            r = pool.get_next_unordered()
            start()
            yield r
    finally:
        ray.shutdown()


class _RayWorker:
    """A Ray actor: one process with its own environment, policy and dynamics."""

    def __init__(self, task: Task, config: EvalConfig):
        _init(task, config)

    def run(self, job):
        return _run(job)


def _write(f, r: dict, bar):
    f.write(jsonio.dumps(compact(r)) + "\n")
    f.flush()
    os.fsync(f.fileno())
    bar.update(1)
    if "error" in r:
        tqdm.write(f"episode {r['method']} seed {r['seed']} failed: {r['error']}")
    else:
        bar.set_postfix(last=f"{r['method']} seed {r['seed']} success={int(r['success'])}")
