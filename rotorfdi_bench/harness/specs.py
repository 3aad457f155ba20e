"""What to run: detector specs, the detector list of a run and the default factory."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from ..utils.jsonio import canonical_json
from .suites import Suite

__all__ = ["DetectorSpec", "default_detector_factory", "parse_detector_list",
           "with_suite_calibration"]


@dataclass(frozen=True)
class DetectorSpec:
    """What to build: ``get_detector(name, **params)``, shown as ``label``.

    ``allow_import`` says whether ``name`` may be a ``module:Class`` import path (its
    module's code runs on import): True only for names the user typed (command line,
    Python code); names read from a suite file are registered detectors only.
    """

    label: str
    name: str
    params: dict = field(default_factory=dict)
    allow_import: bool = False

    def __hash__(self) -> int:  # params is a dict
        return hash((self.label, self.name, canonical_json(self.params)))


def default_detector_factory(spec: DetectorSpec):
    """Build a detector with :func:`rotorfdi_bench.detectors.get_detector`."""
    try:
        from ..detectors import get_detector
    except ImportError:  # package namespace not populated: the registry module itself
        from ..detectors.registry import get_detector

    return get_detector(spec.name, allow_import=spec.allow_import, **spec.params)


def parse_detector_list(names: str | Iterable[str] | None, extra: Iterable[str] = (),
                        suite: Suite | None = None) -> list[DetectorSpec]:
    """Specs from ``"uio,mmp"`` plus ``module:Class`` strings, with the suite's parameters.

    ``names`` and ``extra`` come from the user (command line ``--detectors`` and
    ``--detector``): they may be ``module:Class`` import paths. Without ``names`` the
    suite's default list is used, unless ``extra`` detectors are given (then only
    those); names from the suite file must be registered detectors (built-in or entry
    points), never import paths (data does not run code). Duplicates are dropped (first
    occurrence kept); an empty list is an error.
    """
    from ..detectors.registry import available_detectors, is_registered

    extra = list(extra)
    if names is None:
        items: list[tuple[str, bool]] = [(d, False) for d in suite.detectors] \
            if suite is not None and not extra else []
    elif isinstance(names, str):
        items = [(n.strip(), True) for n in names.split(",")]
    else:
        items = [(str(n).strip(), True) for n in names]
    items += [(str(e).strip(), True) for e in extra]
    seen, specs = set(), []
    for item, from_user in items:
        if not item or item in seen:
            continue
        if not from_user and not is_registered(item):
            where = f" of {suite.path}" if suite is not None and suite.path else ""
            raise ValueError(
                f"[suite] detectors{where}: {item!r} is not a registered detector "
                f"(available: {', '.join(available_detectors())}); a suite file may only "
                "name registered detectors, a module:Class plug-in goes on the command "
                "line: --detector MODULE:CLASS")
        seen.add(item)
        params = suite.params_for(item) if suite is not None else {}
        specs.append(DetectorSpec(label=item, name=item, params=params, allow_import=from_user))
    if not specs:
        raise ValueError("detectors: give at least one detector (e.g. --detectors uio,mmp)")
    return specs


def with_suite_calibration(spec: DetectorSpec, det, suite: Suite,
                           factory: Callable) -> tuple[DetectorSpec, object]:
    """Give the suite's calibration count and seed to detectors that take them.

    A detector whose ``get_params()`` has ``n_calibration`` / ``calibration_seed``, or the
    nested ``evaluator__n_calibration`` / ``evaluator__calibration_seed`` (every built-in),
    gets ``suite.n_calibration_episodes`` / ``suite.calibration_seed`` unless the suite's
    ``[detectors.<name>]`` table or the caller set them.

    Returns
    -------
    spec, detector
        The (possibly extended) spec and a detector built from it.
    """
    try:
        params = det.get_params()
    except Exception:
        return spec, det
    inject = {}
    for prefix in ("", "evaluator__"):
        n_key, seed_key = prefix + "n_calibration", prefix + "calibration_seed"
        if n_key in params and n_key not in spec.params and suite.n_calibration_episodes > 0:
            inject[n_key] = suite.n_calibration_episodes
        if seed_key in params and seed_key not in spec.params:
            inject[seed_key] = suite.calibration_seed
    if not inject:
        return spec, det
    spec = DetectorSpec(spec.label, spec.name, {**spec.params, **inject}, spec.allow_import)
    return spec, factory(spec)
