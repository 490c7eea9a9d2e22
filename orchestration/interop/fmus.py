"""Where the FMU sources live, where they are built, and building them when stale.

The FMUs are built from the slave scripts under ``fmus/<name>/`` into
``build/fmus/`` at the repository root (override with the environment
variable ``TURBINESHELL_FMU_DIR``). Each FMU bundles only what it runs of the
``turbineshell`` package (:data:`BUNDLE`: the physics core and the FMU glue; not the
campaign kernel, its generated products or the build tool). A stamp file next to
each FMU records a hash of its script, that bundle and the FMI guard's source, so a
changed source triggers a rebuild and an unchanged one, or a change elsewhere in
the package, does not.

The command line (``./build_fmus.sh``, which also packages the ``.ssp``) is
:mod:`orchestration.interop.build`.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from turbineshell.fmu.build import BuildError, build_fmu, fmu_sources, is_stale

REPO_ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DIR = REPO_ROOT / "src" / "turbineshell"
#: Results computed once per set of sources (uncontrolled baselines, normalisers).
CACHE_DIR = REPO_ROOT / "build" / "cache"

#: FMU name -> (slave script, model name = FMU file stem).
FMU_SOURCES: dict[str, tuple[Path, str]] = {
    "plant": (REPO_ROOT / "fmus" / "plant" / "turbine_shell_plant.py", "TurbineShellPlant"),
    "deflection": (
        REPO_ROOT / "fmus" / "deflection" / "shell_deflection_estimator.py",
        "ShellDeflectionEstimator",
    ),
    "controller": (
        REPO_ROOT / "fmus" / "controller" / "cascaded_shell_controller.py",
        "CascadedShellController",
    ),
}


#: The parts of the package an FMU carries, relative to :data:`PACKAGE_DIR`.
BUNDLE = ("__init__.py", "core", "fmu/__init__.py", "fmu/glue.py", "fmu/signals.py",
          "fmu/state.py", "fmu/interface.py", "fmu/descriptions.py", "fmu/dataclass_params.py")


def stage_bundle(dest: Path) -> Path:
    """Copy the :data:`BUNDLE` into ``dest/turbineshell`` and return that folder."""
    root = Path(dest) / "turbineshell"
    for part in BUNDLE:
        src, out = PACKAGE_DIR / part, root / part
        if src.is_dir():
            shutil.copytree(src, out, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, out)
    return root


def fmu_dir() -> Path:
    """Folder that receives the built FMUs."""
    return Path(os.environ.get("TURBINESHELL_FMU_DIR", REPO_ROOT / "build" / "fmus")).resolve()


def fmu_path(name: str) -> Path:
    """Path of the built FMU called ``name`` (see :data:`FMU_SOURCES`)."""
    return fmu_dir() / f"{_source(name)[1]}.fmu"


def _source(name: str) -> tuple[Path, str]:
    try:
        return FMU_SOURCES[name]
    except KeyError:
        raise BuildError(
            f"unknown FMU {name!r}: valid names are {', '.join(FMU_SOURCES)}"
        ) from None


def is_current(name: str) -> bool:
    """True if the FMU exists and was built from the current sources."""
    with tempfile.TemporaryDirectory(prefix="fmubundle_") as tmp:
        return _is_current(name, stage_bundle(Path(tmp)))


def _is_current(name: str, bundle: Path) -> bool:
    return not is_stale(fmu_path(name), fmu_sources(_source(name)[0], [bundle]))


def ensure_built(names=None, force: bool = False, log=None) -> dict[str, Path]:
    """Build the named FMUs (all by default) if missing or stale; return their paths."""
    names = list(FMU_SOURCES) if names is None else list(names)
    out = {}
    with tempfile.TemporaryDirectory(prefix="fmubundle_") as tmp:
        bundle = stage_bundle(Path(tmp))  # once: every FMU carries the same bundle
        for name in names:
            script, _ = _source(name)
            if not script.is_file():
                raise BuildError(
                    f"FMU source {script} is missing: build the FMUs from a source checkout"
                )
            if force or not _is_current(name, bundle):
                if log:
                    log(f"building {name} FMU from {script.relative_to(REPO_ROOT)} ...")
                build_fmu(script, fmu_dir(), [bundle])
            out[name] = fmu_path(name)
    return out
