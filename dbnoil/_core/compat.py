"""The module paths of dbnoil 0.1's flat layout, served from their new homes for one release.

dbnoil 0.1 was one flat package (``dbnoil.gng``, ``dbnoil.learner``, ...); its modules now
live in subpackages by phase. ``import dbnoil.gng`` (or ``from dbnoil.gng import GNGU``)
still works through :class:`MovedModuleFinder`, which the package installs on import: it
gives the module at its new path, with a :class:`DeprecationWarning` naming it. Old
paths that are packages now (``dbnoil.world``, ``dbnoil.learner``, ``dbnoil.baselines``,
``dbnoil.experiments``) serve their old public names from the package itself.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

__all__ = ["MOVED_MODULES", "MovedModuleFinder", "install"]

#: Old module path -> its path now.
MOVED_MODULES: dict[str, str] = {
    "dbnoil._demonstrations_base": "dbnoil.data.trajectory",
    "dbnoil._episode_kernel": "dbnoil._kernels.episode",
    "dbnoil._gng_kernel": "dbnoil._kernels.gng",
    "dbnoil._metrics_kernel": "dbnoil._kernels.metrics",
    "dbnoil._mjpf_kernel": "dbnoil._kernels.mjpf",
    "dbnoil._repr": "dbnoil._core.reprs",
    "dbnoil._sequence_base": "dbnoil.expert._sequence_base",
    "dbnoil._sequence_kernel": "dbnoil._kernels.sequence",
    "dbnoil._torch_backend": "dbnoil.expert._torch_backend",
    "dbnoil.actions": "dbnoil.world.actions",
    "dbnoil.atomic": "dbnoil._core.atomic",
    "dbnoil.callbacks": "dbnoil.learner.callbacks",
    "dbnoil.cpds": "dbnoil.expert.cpds",
    "dbnoil.dbn": "dbnoil.expert.dbn",
    "dbnoil.deep": "dbnoil.experiments.deep",
    "dbnoil.demonstration_files": "dbnoil.data.files",
    "dbnoil.demonstrations": "dbnoil.data.demonstrations",
    "dbnoil.em": "dbnoil.expert.em",
    "dbnoil.episode": "dbnoil.learner.episode",
    "dbnoil.expert_format": "dbnoil.expert.file_format",
    "dbnoil.filtering": "dbnoil.expert.filtering",
    "dbnoil.fitting": "dbnoil.expert.fitting",
    "dbnoil.gaussian": "dbnoil.expert.gaussian",
    "dbnoil.gng": "dbnoil.expert.gng",
    "dbnoil.imitation_cost": "dbnoil.learner.imitation_cost",
    "dbnoil.inference": "dbnoil.expert.inference",
    "dbnoil.irl": "dbnoil.baselines.irl",
    "dbnoil.kernel_params": "dbnoil._kernels.params",
    "dbnoil.learner_format": "dbnoil.learner.file_format",
    "dbnoil.metrics": "dbnoil.evaluation.metrics",
    "dbnoil.mjpf": "dbnoil.expert.mjpf",
    "dbnoil.model_checks": "dbnoil.expert.checks",
    "dbnoil.persistence": "dbnoil._core.persistence",
    "dbnoil.plotting": "dbnoil.expert.plotting",
    "dbnoil.qstar": "dbnoil.learner.qstar",
    "dbnoil.qtable": "dbnoil.learner.qtable",
    "dbnoil.report": "dbnoil.experiments.report",
    "dbnoil.report_figures": "dbnoil.experiments.figures",
    "dbnoil.reproduction": "dbnoil.experiments.reproduction",
    "dbnoil.reproduction_files": "dbnoil.experiments.files",
    "dbnoil.resources": "dbnoil.learner.memory",
    "dbnoil.rewards": "dbnoil.learner.rewards",
    "dbnoil.safe_zip": "dbnoil._core.safe_reading",
    "dbnoil.sampling": "dbnoil.expert.sampling",
    "dbnoil.scenarios": "dbnoil.world.scenarios",
    "dbnoil.seeding": "dbnoil._core.seeding",
    "dbnoil.sequence": "dbnoil.expert.sequence",
    "dbnoil.stats": "dbnoil.evaluation.stats",
    "dbnoil.tables": "dbnoil._core.tables",
    "dbnoil.teacher": "dbnoil.world.teacher",
    "dbnoil.tracks": "dbnoil.data.tracks",
    "dbnoil.training_log": "dbnoil.learner.training_log",
    "dbnoil.tuning": "dbnoil.experiments.tuning",
    "dbnoil.validation": "dbnoil._core.validation",
    "dbnoil.vocabulary": "dbnoil.expert.vocabulary",
    "dbnoil.wrappers": "dbnoil.learner.wrappers",
}


class MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """A meta path finder that imports an old module path as its new module."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        new = MOVED_MODULES[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(new)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the new module is already imported."""


def install() -> None:
    """Put one :class:`MovedModuleFinder` on :data:`sys.meta_path` (idempotent)."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
