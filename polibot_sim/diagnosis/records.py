"""The diagnosis' typed records: the stepwise search's state and candidates, a fit's result and the diagnosis'.

One vocabulary from the search to the report: :class:`StepState` is what the stepwise search
(:mod:`.forward`) carries from step to step, :class:`Candidate` an effect judged at a step (by its linear
prediction, then by its refit), :class:`FitResult` what :func:`.fitting.fit_model` returns to the ``fit``
command and :class:`DiagnosisResult` what :func:`.diagnose.diagnose` returns to the ``diagnose`` command,
its JSON (:meth:`DiagnosisResult.as_dict`) and its report.  The ranking entries and step records inside a
diagnosis are the JSON's own dicts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .settings import UNEXPLAINED


@dataclass
class BagCase:
    """One bag to diagnose or fit."""
    name: str
    fd: object
    terrain: str | None = None

    @property
    def ground(self) -> str:
        """The ground its simulations meet: the terrain given, else the one the bag names (``terrain_of``)."""
        from ..validation.replay_sim import terrain_of  # the records stay free of the physics at import

        return self.terrain or terrain_of(self.fd, self.name)[0]


class ModelFit(NamedTuple):
    """A model's parameters and what it leaves, per bag."""
    theta: np.ndarray  #: the joint parameter vector of the effects fitted, in their order
    vals: Any  #: the validations of every bag (``None`` where the refit failed)
    blocks: Any  #: the residual blocks of every bag (:func:`.stepwise.blocks_of`)


@dataclass(eq=False)  # compared by identity (the search asks "is it one of the refitted?")
class Candidate:
    """An effect judged at a step: its predicted gain beyond the kept effects, then its refit's."""
    effect: str
    blocks: tuple[str, ...] = ()  #: the blocks it is judged on (with the kept effects')
    pred: float | None = None  #: the gain its linear prediction makes (half cost removed)
    null: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: the same fit's gains on the null copies
    F: float = float("nan")  #: the predicted gain over the null copies' mean
    p: float = float("nan")  #: the p-value of F, F(k, k B)
    k: int = 0  #: its number of parameters
    c0: float = 0.0  #: the half cost on its blocks before it
    pred_params: dict = field(default_factory=dict)  #: its predicted parameter values
    obs: float | None = None  #: the gain its refit makes (None: not refitted)
    F_obs: float | None = None  #: the refit's gain over the null copies' mean
    p_obs: float | None = None  #: the p-value of F_obs
    fit: ModelFit | None = None  #: the refit of the kept effects with it
    J: np.ndarray | None = None  #: the refit's columns at its end
    n_eval: int = 0  #: the refit's evaluations

    @property
    def F_judged(self) -> float:
        """The F it is judged by: its refit's where it was refitted, else its prediction's."""
        return self.F if self.F_obs is None else self.F_obs

    @property
    def p_judged(self) -> float:
        """The p-value it is judged by (as :attr:`F_judged`)."""
        return self.p if self.p_obs is None else self.p_obs


class Confounded(NamedTuple):
    """A kept effect and a candidate that explains the bags as well (look-alikes)."""
    kept: str
    rival: str
    candidate: Candidate  #: the rival's refit at the step they were named alike


@dataclass
class Addition:
    """A kept effect's entry in the search's history: the step that added it."""
    effect: str
    before: Any  #: the validations of the model before it
    cand: Candidate  #: its candidate record (the refit that added it)
    rivals: list[str]  #: the candidates named alike at that step
    before_blocks: Any  #: the residual blocks of the model before it


@dataclass
class Dropped:
    """An effect taken out of the model, or never let in, and why."""
    effect: str
    F: float
    p: float
    reason: str


@dataclass
class BackwardTest:
    """A kept effect's final backward test: the model with all the others refitted without it."""
    effect: str
    delta: float  #: the half cost the others leave beyond the joint fit's
    null_mean: float  #: the mean first-order gain of its columns on the null copies
    F: float
    p: float
    level: float
    others: list[str]  #: the kept effects refitted without it
    fit: ModelFit | None  #: their refit (None: decided at first order, no refit made)

    @property
    def first_order(self) -> bool:
        """Whether *delta* is the first order's lower bound (forward._first_order), no refit made."""
        return self.fit is None


@dataclass
class SignatureTest:
    """A kept effect's physical signature (``Effect.must_show_on``): what its columns remove, to first order from
    the joint fit, of what the model without it leaves on those blocks alone, beyond the other kept effects'
    columns there, against the same fit on the null copies' blocks."""
    effect: str
    signal: tuple[str, ...]  #: the effect's must_show_on ('static_pitch', 'attitude', ...)
    gain: float
    null_mean: float
    F: float
    p: float
    level: float
    without: float | None = None  #: where it does not show: the model without it over the copies' largest cost

    @property
    def words(self) -> str:
        """The signal in words ("static pitch")."""
        return " and ".join(m.replace("_", " ") for m in self.signal)

    @property
    def needed(self) -> bool:
        """Its signature is absent, but the model without it leaves the bags unexplained: it stays."""
        return not self.shows and self.without is not None and self.without > UNEXPLAINED

    @property
    def shows(self) -> bool:
        return self.p < self.level


@dataclass
class JointFit:
    """A kept effect's joint fit with its look-alike: its values and marginal intervals there."""
    partner: str  #: the look-alike it was fitted with
    params: dict[str, float]
    ci: dict[str, list[float]]
    test: dict | None = None  #: the look-alike's gain beyond the kept model against the null (on the kept one)
    start: str = ""  #: where the joint fit that was kept started (forward._joint_fit)


@dataclass
class StandIn:
    """A kept effect whose fit is not one constant over the run, or sits at a bound."""
    effect: str
    split: str | None  #: the split of the run its parts differ on (None: at a bound)
    p: float  #: the stability test's p-value (nan at a bound)
    parts: list[dict[str, float]]  #: the values each part asks for (one part at a bound)
    level: float  #: the test's level (Bonferroni over effects and splits)
    at_bound: list[str] | None = None  #: the parameters at their bound
    reason: str = ""  #: the sentence the ranking gives

    def as_dict(self) -> dict:
        return {"effect": self.effect, "split": self.split, "p": self.p, "parts": self.parts, "level": self.level,
                "at_bound": self.at_bound}


@dataclass
class StepState:
    """The stepwise search's state: the model as it stands and how it got there."""
    kept: list[str]  #: the kept effects, in the order they entered
    theta: np.ndarray  #: their joint parameter vector
    vals: Any  #: the model's validations of every bag
    blocks: Any  #: the model's residual blocks of every bag
    steps: list[dict] = field(default_factory=list)  #: the step records (the JSON's "steps")
    history: list[Addition] = field(default_factory=list)  #: the additions of the kept effects
    confounded: list[Confounded] = field(default_factory=list)
    dropped: list[Dropped] = field(default_factory=list)
    excluded: set[str] = field(default_factory=set)  #: effects no longer candidates
    last_candidates: list[Candidate] = field(default_factory=list)  #: the candidates on what the model leaves
    stand_ins: list[StandIn] = field(default_factory=list)
    stays: dict[str, BackwardTest] = field(default_factory=dict)  #: why each kept effect stayed
    signatures: dict[str, SignatureTest] = field(default_factory=dict)  #: the kept effects' signature tests
    joint: dict[str, JointFit] = field(default_factory=dict)  #: look-alikes' joint fits, by effect
    fresh: tuple[str, ...] = ()  #: the kept effects the candidates' columns were last taken at
    relinearised: list[list[str]] = field(default_factory=list)  #: each set of kept effects relinearised at


@dataclass
class FitResult:
    """A joint fit of named effects (``fit``; :func:`.fitting.fit_model`, :func:`.fitting.fit_effects`)."""
    effects: list  #: the effects at their fitted values
    params: dict[str, float]  #: fitted values ("effect.param" when more than one effect)
    ci: dict[str, list[float]]  #: 95 % intervals
    sigmas: dict[str, float]  #: each value's distance from off in standard errors
    validations: list  #: every bag's validation with the effects
    cost: float  #: 0.5 |r|^2 on the blocks fitted
    n_eval: int  #: the effects' evaluations (each a simulation of every bag for a physical effect)


JSON_KEYS = ("baseline", "ranking", "not_applicable", "selected", "model", "steps", "unexplained", "next_run",
             "null", "cache", "threshold")


@dataclass
class DiagnosisResult:
    """What :func:`.diagnose.diagnose` finds; its fields but the validations are the ``--json`` file's keys."""
    baseline: Any  #: the nominal model's metrics (one bag: a dict, several: a list)
    ranking: list[dict]  #: kept effects first, in the order they were added, then the rest
    not_applicable: list[dict]  #: effects these bags cannot show, and why
    selected: list[str]  #: the kept effects
    model: dict  #: the model found: its effects and metrics
    steps: list[dict]
    unexplained: dict | None  #: what the model leaves beyond its own copies
    next_run: dict | None  #: the run that separates look-alikes
    null: dict  #: the null copies behind the tests
    cache: dict  #: the simulation cache's counts
    threshold: dict
    base_vals: list = field(repr=False, default_factory=list)  #: the nominal model's validations
    final_vals: list = field(repr=False, default_factory=list)  #: the model found's validations

    def as_dict(self) -> dict:
        """The JSON the ``diagnose`` command writes (without its wall time and multi-bag summary)."""
        return {k: getattr(self, k) for k in JSON_KEYS}

    def __getitem__(self, key: str):
        """The JSON's key *key*: scripts written against the JSON read the result as they read the file."""
        if key not in JSON_KEYS:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        return getattr(self, key) if key in JSON_KEYS else default
