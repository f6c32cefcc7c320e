"""The harness's configuration: everything an evaluation worker needs to build its policy,
dynamics and environment, with the library's ``GuidanceConfig`` and ``SimConfig`` nested in it,
saved whole in every run's ``setup.json``."""

from __future__ import annotations

from dataclasses import dataclass, field

from diffsim_guide.types import GuidanceConfig, SimConfig, check_finite


@dataclass
class EvalConfig:
    """Everything an evaluation worker needs to build its policy, dynamics and environment."""

    task: str = "can"
    policy: str = "checkpoints/policy.pt"
    wm: str | None = "checkpoints/wm.pt"
    spec: str = "G(can_tilt_deg < 5)"
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    sampler: str | None = None  # override the checkpoint's sampler ('ddpm' | 'ddim')
    # guide (and rank) from the first step ('always'), or only while the task is in a phase of
    # its own (Can: 'transport', once the can is lifted)
    guide_during: str = "always"
    # a conflict with the task: after this many consecutive chunks declined for the task's progress the
    # episode stops guiding (the policy's own chunks from then on) and records the step (None: never)
    conflict_after: int | None = 3
    horizon_steps: int | None = None  # None: the task's
    # world-model data collection (eval/rollouts.py): keep each episode's state vectors and
    # executed actions, and add Gaussian noise of this std to the executed actions that
    # guidance may change (not the frozen ones)
    record: bool = False
    action_noise: float = 0.0
    score: tuple = ()  # more formulas every episode is scored against, beside ``spec`` (a suite's)

    def __post_init__(self):
        if isinstance(self.guidance, dict):
            self.guidance = GuidanceConfig(**self.guidance)
        if isinstance(self.sim, dict):
            self.sim = SimConfig(**self.sim)
        self.score = tuple(str(s) for s in self.score)
        if self.sampler not in (None, "ddpm", "ddim"):
            raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {self.sampler!r}")
        check_finite("action_noise", self.action_noise, 0.0)
        if self.conflict_after is not None and self.conflict_after < 1:
            raise ValueError(f"conflict_after must be at least 1 (or None: never), got {self.conflict_after}")
        if self.horizon_steps is not None and self.horizon_steps < 1:
            raise ValueError(f"horizon_steps must be at least 1, got {self.horizon_steps}")


# The configuration's version, recorded in every run's setup.json as ``config_version``. Bump it when
# a field is added, and enter the field in ADDED_FIELDS with the value that does what a run made before
# the field existed did (tests/eval/test_config.py holds the list of fields and fails until both are done).
CONFIG_VERSION = 4

# field (as setup.json nests it) -> (the first version that records it, the value that reproduces a run made
# before it). A run recorded before a field existed is read with that value, not with today's default: a run
# made before the progress rule resumes only without it. Versions before 2 were not recorded: a stored run
# without ``config_version`` is version 1, and may lack any of the fields that version 2 lists.
ADDED_FIELDS: dict[str, tuple[int, object]] = {
    "config.guidance.future": (2, "weak"),  # before it, --anchor episode cut windows at the prediction's end
    "config.guidance.final_keep_best": (2, False),  # the final ascent returned its last iterate
    "config.sim.prune_parked": (2, None),  # each engine's own default
    "config.guidance.antecedents": (2, "guided"),  # implications were guided whole
    "config.guidance.progress_tol": (2, None),  # no progress rule: do-no-harm compared robustness only
    "config.guidance.progress_keep": (2, 1.0),  # the rule's first form: the whole of the policy's progress
    "config.guidance.judge_samples": (3, 1),  # the refining dynamics judged one guided chunk
    "config.guidance.judge_during": (3, "always"),
    "config.guidance.progress_stall": (4, None),
    "config.conflict_after": (4, None),  # guidance went on whatever the declines  # no stall test: the tolerance alone
    "config.guidance.progress_budget": (4, None),  # no budget: a chunk short of the progress rule was declined
    "config.guidance.rank_keeps_task": (4, False),  # sample-and-rank ranked every draw
}

# fields that change nothing while another field has this value (compared only where they act)
INERT_WHEN: dict[str, tuple[str, object]] = {
    "config.guidance.progress_keep": ("config.guidance.progress_tol", None),
    "config.guidance.progress_budget": ("config.guidance.progress_tol", None),
    "config.guidance.progress_stall": ("config.guidance.progress_tol", None),
}


def stored_config(flat: dict, where) -> dict:
    """A run's stored configuration (``flat``: setup.json's fields flattened to dotted names), each
    field it lacks filled with the value that does what the run did (ADDED_FIELDS). Raises
    ValueError, naming ``where``, for a configuration from a newer version, for none at all, or for
    one that lacks a field whose old value is unknown."""
    version = flat.get("config_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ValueError(f"{where}: config_version must be a positive integer, got {version!r}")
    if version > CONFIG_VERSION:
        raise ValueError(f"{where} was written by a newer diffsim-guide (configuration version {version}; this one "
                         f"reads up to {CONFIG_VERSION}): resume it with that version")
    if not any(k.startswith("config.") for k in flat):
        raise ValueError(f"{where} records no configuration: what its episodes ran is unknown, so it is not resumed; "
                         "choose another --out")
    filled = dict(flat)
    for key in _current_fields():
        if key in flat:
            continue
        added, legacy = ADDED_FIELDS.get(key, (None, None))
        if added is None or version >= added:
            reason = (f"lacks {key}, which its version ({version}) had" if added is not None
                      else f"lacks {key}, whose value for it is unknown")
            raise ValueError(f"{where} {reason}: not resumed; choose another --out")
        filled[key] = legacy
    return filled


def _current_fields() -> list[str]:
    from dataclasses import asdict

    from diffsim_guide import jsonio

    return list(flat_fields(jsonio.finite({"config": asdict(EvalConfig())})))


def flat_fields(d: dict, prefix: str = "") -> dict:
    """``d``'s nested dictionaries as one, keys joined with dots (``sha256``'s paths kept whole)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and k != "sha256":
            out.update(flat_fields(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def differences(old: dict, new: dict, keys) -> list[str]:
    """The ``keys`` whose values differ between two flattened configurations, leaving out a field
    that acts in neither (INERT_WHEN)."""
    def acts(d, k):
        other, value = INERT_WHEN.get(k, (None, None))
        return other is None or d.get(other) != value

    return [k for k in keys if old.get(k) != new.get(k) and (acts(old, k) or acts(new, k))]
