"""Episode source of a run: a suite's scenario, its design kit and an optional episode cache."""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Sequence
from pathlib import Path

from ..utils.integrity import sign, verify
from ..utils.jsonio import atomic_write_bytes, canonical_json
from .identity import source_hash
from .suites import Suite

__all__ = ["ScenarioSource"]


class ScenarioSource:
    """Episodes and design kit of a suite scenario (picklable; built lazily in workers).

    This is the runner's episode-source protocol: ``episodes(seeds)`` and
    ``design_kit()`` (and, for suites with several rigs, ``for_rig(rig_seed)``). The
    calibration episodes are not configured here: the runner asks the kit for the
    suite's count and seed (``kit.calibration_episodes(n, seed)``) and detectors get
    them as their parameters.

    Parameters
    ----------
    scenario : dict
        The suite's ``[scenario]`` table.
    fast_truth : bool
        Truth model of the episodes and of the design kit's recordings: True (default,
        what the benchmark scores) the fast perturbation form of the varied rig
        (:mod:`rotorfdi_bench.episodes.perturbed`, where the rig family has one: physics
        faults and coupled rig families fall back to the exact model), False the exact
        model (``make_episode(..., fast_truth=False)``, the reference of the tests). The
        two agree to about 1e-8 of the signal peak (``tests/test_perturbed.py``); both
        use the same random draws, faults, onsets, noise and labels. The choice is part
        of :attr:`cache_key` and of :attr:`truth_identity` (the runner folds it into
        every detector's run-directory key), so results of one are never reused for
        the other.
    cache_dir : path, optional
        If given, simulated episodes are cached as ``cache_dir/<cache_key>/<seed>.npz``
        and reused. :attr:`cache_key` hashes the resolved scenario (defaults included),
        the truth model form and the package's code and data files
        (:func:`~.identity.source_hash`), so a changed scenario or simulator never reads
        stale episodes. Each file has a tag ``<seed>.npz.hmac`` (HMAC-SHA256 under this
        machine's key, :mod:`rotorfdi_bench.utils.integrity`): an episode (and so its
        labels) is read only if the tag matches its bytes; an edited, damaged, untagged
        or foreign one is simulated again and rewritten.
    """

    def __init__(self, scenario: dict, cache_dir: str | os.PathLike | None = None,
                 fast_truth: bool = True):
        if not isinstance(fast_truth, bool):
            raise ValueError(f"fast_truth must be True or False, got {fast_truth!r}")
        self.scenario_dict = dict(scenario)
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        self.fast_truth = fast_truth
        self._scenario = None
        self._cache_key = None

    @classmethod
    def from_suite(cls, suite: Suite, cache_dir=None, fast_truth: bool = True
                   ) -> "ScenarioSource":
        """Source of ``suite.scenario``."""
        return cls(suite.scenario, cache_dir, fast_truth)

    def for_rig(self, rig_seed: int) -> "ScenarioSource":
        """The source of the same scenario on another rig (``rig_seed`` replaced)."""
        return type(self)({**self.scenario_dict, "rig_seed": int(rig_seed)}, self.cache_dir,
                          self.fast_truth)

    @property
    def truth_identity(self) -> str:
        """``"fast"`` or ``"exact"``: the truth model form (see the class docstring)."""
        return "fast" if self.fast_truth else "exact"

    @property
    def kit_key(self) -> str:
        """Identity of :meth:`design_kit`'s kit: the resolved scenario and the truth form
        (equal keys give equal kits; the fit tasks memoise prepared kits by it)."""
        text = canonical_json({"scenario": self.scenario.to_dict(),
                               "truth": self.truth_identity})
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_scenario"] = None
        return state

    @property
    def scenario(self):
        """The :class:`~rotorfdi_bench.episodes.scenario.Scenario` (built on first use)."""
        if self._scenario is None:
            from ..episodes.scenario import Scenario

            self._scenario = Scenario.from_dict(dict(self.scenario_dict))
        return self._scenario

    def validate(self) -> None:
        """Build the scenario now so that a bad table fails before any work."""
        _ = self.scenario

    @property
    def cache_key(self) -> str:
        """Hash of the resolved scenario and of the package files (episode cache key)."""
        if self._cache_key is None:
            text = canonical_json({"scenario": self.scenario.to_dict(), "code": source_hash(),
                                   "truth": self.truth_identity})
            self._cache_key = hashlib.sha256(text.encode()).hexdigest()[:16]
        return self._cache_key

    def _cache_path(self, seed: int) -> Path | None:
        if self.cache_dir is None:
            return None
        return Path(self.cache_dir) / self.cache_key / f"{int(seed)}.npz"

    def _purpose(self, seed: int) -> str:
        return f"episode:{self.cache_key}:{int(seed)}"

    def _load_cached(self, seed: int):
        """The cached recording of ``seed`` if its tag verifies, else None."""
        from ..episodes.recording import Recording

        p = self._cache_path(seed)
        if p is None or not p.is_file():
            return None
        try:
            data = p.read_bytes()
            tag = p.with_name(p.name + ".hmac").read_text().strip()
        except OSError:
            return None
        if not verify(data, self._purpose(seed), tag):
            return None  # edited, damaged or written elsewhere: never read its labels
        try:
            return Recording.load_npz(io.BytesIO(data))
        except Exception:  # tagged but unreadable (e.g. an old format): simulate again
            return None

    def _store(self, seed: int, rec) -> None:
        p = self._cache_path(seed)
        if p is None:
            return
        rec.save_npz(p)
        data = p.read_bytes()
        atomic_write_bytes(p.with_name(p.name + ".hmac"),
                           sign(data, self._purpose(seed)).encode())

    def episodes(self, seeds: Sequence[int]) -> list:
        """Recordings (with truth) of ``seeds``, batched; verified cached ones are loaded."""
        from ..episodes.assembly import make_episodes

        out: dict[int, object] = {}
        missing = []
        for s in seeds:
            rec = self._load_cached(int(s))
            if rec is not None:
                out[int(s)] = rec
            else:
                missing.append(int(s))
        if missing:
            recs = make_episodes(self.scenario, missing, fast_truth=self.fast_truth)
            for s, rec in zip(missing, recs, strict=False):
                out[s] = rec
                self._store(s, rec)
        return [out[int(s)] for s in seeds]

    def design_kit(self):
        """``DesignKit(scenario, fast_truth)``: what a detector designer may know about the
        scenario, its recordings from the same truth model form as the episodes."""
        from ..episodes.designkit import DesignKit

        return DesignKit(self.scenario, fast_truth=self.fast_truth)
