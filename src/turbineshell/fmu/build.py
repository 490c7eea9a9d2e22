"""Build, post-process and validate pythonfmu FMUs.

Usage::

    python -m turbineshell.fmu.build build SCRIPT.py -o OUT_DIR [-p src/turbineshell] [--if-stale]
    python -m turbineshell.fmu.build validate X.fmu [Y.fmu ...]

Both exit non-zero with a message on stderr if pythonfmu fails or a check finds problems.

Post-processing of ``modelDescription.xml`` (idempotent):

* ``<UnitDefinitions>`` with K (display degC), m (display mm), W, J, s, W/K and every other
  unit found, from the declaration's unit table (``turbineshell.fmu.interface``:
  ``UNIT_DEFINITIONS``, ``STANDARD_UNITS``); ``unit``/``displayUnit`` on each Real from the
  description's trailing ``[unit]``;
* ``<DefaultExperiment startTime="0">`` (stop/step come from the slave, see
  ``GuardedSlave.default_stop_time`` / ``default_step_size``);
* ``<ModelStructure>`` ``<Outputs>`` and ``<InitialUnknowns>`` (PythonFMU issue #193).

The FMI guard (:func:`install_guard`): ``guard/fmi2_guard.c`` is compiled with the
machine's C compiler (``$CC``, else ``cc`` or ``gcc``) and becomes
``binaries/linux64/<id>.so``, the library hosts load; pythonfmu's binary moves to
``<id>.pythonfmu.so`` beside it. The guard enforces the FMI 2.0 co-simulation state
machine and the communication time, and answers misuse with fmi2Error (which pythonfmu
cannot). It also writes ``resources/guard.txt`` (:func:`guard_settings`): the GUID the
guard accepts at ``fmi2Instantiate``, the longest communication step
(:data:`turbineshell.fmu.glue.MAX_STEP_S`) and the entries of ``resources/`` that must be
there. Without a C compiler the FMU keeps pythonfmu's binary alone, with a warning.

A ``<name>.fmu.sources.json`` file next to the FMU records a hash of the sources; see
:func:`is_stale`.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from turbineshell.files import replaced_atomically
from turbineshell.fmu.glue import MAX_STEP_S, parse_unit
from turbineshell.fmu.interface import BASE_UNITS, STANDARD_UNITS
from turbineshell.fmu.interface import UNIT_DEFINITIONS as KNOWN_UNITS

__all__ = [
    "BuildError", "build_fmu", "postprocess_fmu", "install_guard", "has_guard", "guard_settings",
    "validate", "is_stale", "sources_hash", "fmu_sources", "main",
]

MODEL_DESCRIPTION = "modelDescription.xml"
GUARD_SOURCE = Path(__file__).with_name("guard") / "fmi2_guard.c"
#: The FMI 2.0 headers, vendored once: the guard and the C host (``hosts/c``) use them.
GUARD_HEADERS = GUARD_SOURCE.parent / "fmi2"
GUARDED_BINARY_DIR = "binaries/linux64/"
INNER_SUFFIX = ".pythonfmu.so"
#: The guard's settings inside the FMU (read by fmi2Instantiate).
GUARD_SETTINGS = "resources/guard.txt"
#: pythonfmu build options: the FMU states are implemented by GuardedSlave.
PYTHONFMU_OPTIONS = ("--handle-state", "--serialize-state")

# element order inside <fmiModelDescription> (FMI 2.0 schema)
_ORDER = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
          "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
          "ModelStructure"]
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class BuildError(RuntimeError):
    """pythonfmu failed or the FMU did not validate."""


def _fmt(x: float) -> str:
    return f"{x:.15g}"


# ---------------------------------------------------------------------- hashing / staleness
def _source_files(sources: Iterable[Path]) -> list[tuple[str, Path]]:
    files = []
    for src in map(Path, sources):
        if src.is_dir():
            for f in sorted(src.rglob("*")):
                if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
                    files.append((f"{src.name}/{f.relative_to(src).as_posix()}", f))
        elif src.is_file():
            files.append((src.name, src))
        else:
            raise FileNotFoundError(f"source {src} does not exist")
    return files


def sources_hash(sources: Iterable[Path]) -> str:
    """SHA-256 over the names and contents of the source files/dirs (``__pycache__`` skipped)."""
    import pythonfmu

    h = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for name, path in _source_files(sources):
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def fmu_sources(script: Path, package_dirs: Sequence[Path] = (), *, guard: bool = True
                ) -> list[Path]:
    """What an FMU is built from, for its staleness hash: the slave script, the bundled
    package folders and, with the FMI guard, the guard's C source."""
    return [Path(script), *map(Path, package_dirs), *([GUARD_SOURCE] if guard else [])]


def _stamp_path(fmu_path: Path) -> Path:
    return fmu_path.with_name(fmu_path.name + ".sources.json")


def is_stale(fmu_path: Path, sources: Iterable[Path]) -> bool:
    """True if ``fmu_path`` or its stamp is missing or the sources changed since it was built."""
    fmu_path, stamp = Path(fmu_path), _stamp_path(Path(fmu_path))
    if not fmu_path.is_file() or not stamp.is_file():
        return True
    try:
        recorded = json.loads(stamp.read_text())["sha256"]
    except (ValueError, KeyError):
        return True
    return recorded != sources_hash(sources)


# ---------------------------------------------------------------------- XML post-processing
def _place(root: ET.Element, elem: ET.Element) -> None:
    """Insert ``elem`` into ``root`` at its schema position (replacing one of the same tag)."""
    old = root.find(elem.tag)
    if old is not None:
        root.remove(old)
    rank = _ORDER.index(elem.tag)
    pos = len(root)
    for i, child in enumerate(root):
        if child.tag in _ORDER and _ORDER.index(child.tag) > rank:
            pos = i
            break
    root.insert(pos, elem)


def _initial(sv: ET.Element) -> str:
    if sv.get("initial"):
        return sv.get("initial")
    causality, variability = sv.get("causality", "local"), sv.get("variability", "continuous")
    if variability == "constant" or causality in ("parameter", "input"):
        return "exact"
    return "calculated"


def postprocess_model_description(xml: bytes) -> bytes:
    """Return ``xml`` with units, DefaultExperiment and ModelStructure completed."""
    root = ET.fromstring(xml)
    variables = root.find("ModelVariables")
    svs = list(variables) if variables is not None else []

    used = []
    for sv in svs:
        real = sv.find("Real")
        if real is None:
            continue
        for attr in ("unit", "displayUnit", "relativeQuantity"):
            real.attrib.pop(attr, None)
        unit = parse_unit(sv.get("description"))
        if unit:
            # "[K, difference]" marks a temperature difference: same unit, but
            # relativeQuantity tells importers not to apply the degC offset.
            unit, _, qualifier = (part.strip() for part in unit.partition(","))
            real.set("unit", unit)
            if qualifier == "difference":
                real.set("relativeQuantity", "true")
            else:
                displays = KNOWN_UNITS.get(unit, ({}, []))[1]
                if displays:
                    real.set("displayUnit", displays[0][0])
            used.append(unit)

    units = ET.Element("UnitDefinitions")
    for name in list(STANDARD_UNITS) + sorted(set(used) - set(STANDARD_UNITS)):
        u = ET.SubElement(units, "Unit", name=name)
        base, displays = KNOWN_UNITS.get(name, ({}, []))
        if base:
            ET.SubElement(u, "BaseUnit", {k: str(base[k]) for k in BASE_UNITS if k in base})
        for dname, factor, offset in displays:
            attrs = {"name": dname}
            if factor != 1.0:
                attrs["factor"] = _fmt(factor)
            if offset != 0.0:
                attrs["offset"] = _fmt(offset)
            ET.SubElement(u, "DisplayUnit", attrs)
    _place(root, units)

    exp = root.find("DefaultExperiment")
    exp = ET.Element("DefaultExperiment") if exp is None else exp
    exp.set("startTime", exp.get("startTime", "0"))
    _place(root, exp)

    structure = root.find("ModelStructure")
    if structure is None:
        structure = ET.Element("ModelStructure")
    old = {(child.tag, u.get("index")): u.attrib for child in structure for u in child}
    for tag in ("Outputs", "InitialUnknowns"):
        for child in structure.findall(tag):
            structure.remove(child)
    outputs, unknowns = ET.Element("Outputs"), ET.Element("InitialUnknowns")
    for i, sv in enumerate(svs, start=1):
        causality = sv.get("causality", "local")
        if causality == "output":
            ET.SubElement(outputs, "Unknown", old.get(("Outputs", str(i)), {"index": str(i)}))
        if (causality == "output" and _initial(sv) in ("approx", "calculated")) or (
            causality == "calculatedParameter"
        ):
            attrs = old.get(("InitialUnknowns", str(i)), {"index": str(i)})
            ET.SubElement(unknowns, "Unknown", attrs)
    # schema order: Outputs, Derivatives, InitialUnknowns
    if len(outputs):
        structure.insert(0, outputs)
    if len(unknowns):
        structure.append(unknowns)
    _place(root, structure)

    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _read_members(fmu_path: Path) -> list[tuple[zipfile.ZipInfo, bytes]]:
    with zipfile.ZipFile(fmu_path) as zin:
        return [(info, zin.read(info)) for info in zin.infolist()]


def _rewrite(fmu_path: Path, members) -> None:
    """Write ``members`` (``(ZipInfo, bytes)`` pairs) as ``fmu_path``, replacing it in
    one rename (a half-written FMU is never left under its name)."""
    with replaced_atomically(fmu_path) as tmp, zipfile.ZipFile(tmp, "w") as zout:
        for info, data in members:
            zout.writestr(info, data)


def postprocess_fmu(fmu_path: Path) -> None:
    """Rewrite ``modelDescription.xml`` inside ``fmu_path``; every other member is copied as is."""
    fmu_path = Path(fmu_path)
    members = _read_members(fmu_path)
    if MODEL_DESCRIPTION not in [info.filename for info, _ in members]:
        raise BuildError(f"{fmu_path}: no {MODEL_DESCRIPTION}")
    _rewrite(fmu_path, [(info, postprocess_model_description(data)
                         if info.filename == MODEL_DESCRIPTION else data)
                        for info, data in members])


# ---------------------------------------------------------------------- FMI guard
def _c_compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_guard(out: Path) -> Path | None:
    """Compile the FMI guard to ``out``; None if this machine has no C compiler."""
    cc = _c_compiler()
    if cc is None:
        return None
    headers = GUARD_HEADERS
    # -z nodelete: a host's dlclose must not run the guard's exit handler early
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
           "-Wl,-z,nodelete", "-o", str(out), str(GUARD_SOURCE), "-ldl", "-lpthread", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMI guard failed ({' '.join(cmd)}):\n"
                         f"{proc.stdout}{proc.stderr}")
    return out


@functools.cache
def _compiled_guard(source_digest: str, cc: str | None) -> bytes | None:
    """The guard's binary for one source and compiler (the three FMUs of a build share
    one compilation)."""
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="fmi2guard_") as tmp:
        return compile_guard(Path(tmp) / "guard.so").read_bytes()


def install_guard(fmu_path: Path, log=None) -> bool:
    """Put the compiled FMI guard in front of pythonfmu's Linux binary and write its
    settings, ``resources/guard.txt`` (:func:`guard_settings`), into the FMU (idempotent).

    Returns False, after a warning through ``log`` (default: stderr), if no C compiler
    was found; the FMU is then left with pythonfmu's binary alone.
    """
    fmu_path = Path(fmu_path)
    guard = _compiled_guard(hashlib.sha256(GUARD_SOURCE.read_bytes()).hexdigest(),
                            _c_compiler())
    if guard is None:
        message = (f"warning: {fmu_path.name}: no C compiler ($CC, cc or gcc), so the FMI "
                   "guard (state machine and time checks) is not installed")
        (log or (lambda m: print(m, file=sys.stderr)))(message)
        return False
    members = {info.filename: (info, data) for info, data in _read_members(fmu_path)}
    libraries = [n for n in members if n.startswith(GUARDED_BINARY_DIR)
                 and n.endswith(".so") and not n.endswith(INNER_SUFFIX)]
    if len(libraries) != 1:
        raise BuildError(f"{fmu_path}: expected one {GUARDED_BINARY_DIR}*.so, "
                         f"found {libraries}")
    name = libraries[0]
    inner = name[: -len(".so")] + INNER_SUFFIX
    if inner not in members:  # first time: pythonfmu's binary moves aside
        info, data = members.pop(name)
        info.filename = inner
        members[inner] = (info, data)
    info = zipfile.ZipInfo(name, date_time=members[inner][0].date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o755 << 16
    members[name] = (info, guard)
    settings = zipfile.ZipInfo(GUARD_SETTINGS, date_time=members[inner][0].date_time)
    settings.compress_type = zipfile.ZIP_DEFLATED
    settings.external_attr = 0o644 << 16
    members[GUARD_SETTINGS] = (settings, guard_settings(members).encode())
    _rewrite(fmu_path, list(members.values()))
    return True


def guard_settings(members) -> str:
    """The text of ``resources/guard.txt`` for an FMU whose members are ``members`` (a
    mapping of names to ``(ZipInfo, bytes)``): ``guid=`` the model description's GUID,
    ``max_step_s=`` :data:`~turbineshell.fmu.glue.MAX_STEP_S` and one ``require=`` per
    top-level entry of ``resources/`` (``name/`` for a folder), which the guard checks
    before pythonfmu reads them."""
    if MODEL_DESCRIPTION not in members:
        raise BuildError(f"no {MODEL_DESCRIPTION}")
    guid = ET.fromstring(members[MODEL_DESCRIPTION][1]).get("guid")
    if not guid or any(c in guid for c in "\r\n") or len(guid.encode()) > 255:
        raise BuildError(f"{MODEL_DESCRIPTION} has no usable guid ({guid!r}: the guard "
                         "takes one line of at most 255 bytes)")
    max_step = float(MAX_STEP_S)
    if not (0.0 < max_step < float("inf")):
        raise BuildError(f"MAX_STEP_S = {MAX_STEP_S!r} is not a finite number > 0")
    entries = set()
    for name in members:
        if name.startswith("resources/") and name != GUARD_SETTINGS:
            first, sep, _ = name[len("resources/"):].partition("/")
            if first:
                entries.add(first + sep)
    lines = ["# FMI guard settings, written by turbineshell.fmu.build.install_guard",
             f"guid={guid}", f"max_step_s={max_step!r}"]
    lines += [f"require={entry}" for entry in sorted(entries)]
    return "\n".join(lines) + "\n"


def has_guard(fmu_path: Path) -> bool:
    """True if ``fmu_path`` carries the FMI guard in front of pythonfmu's binary."""
    with zipfile.ZipFile(fmu_path) as z:
        return any(n.startswith(GUARDED_BINARY_DIR) and n.endswith(INNER_SUFFIX)
                   for n in z.namelist())


# ---------------------------------------------------------------------- validation
def _fmutool_command() -> list[str]:
    exe = Path(sys.executable).with_name("fmutool")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("fmutool")
    return [found] if found else [sys.executable, "-m", "fmu_manipulation_toolbox"]


def validate(fmu_path: Path) -> list[str]:
    """Problems reported by ``fmpy.validation.validate_fmu`` and ``fmutool -input X -check``.

    fmutool 2.0 exits with 7 when ``-check`` finds errors and logs them as ``ERROR | ...``
    lines on stdout; both are turned into problems.  An empty list means the FMU passed.
    """
    from fmpy.validation import validate_fmu

    fmu_path = Path(fmu_path)
    problems = [f"fmpy: {p}" for p in validate_fmu(str(fmu_path))]
    cmd = _fmutool_command() + ["-input", str(fmu_path), "-check"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return problems + [f"fmutool could not run: {exc}"]
    out = _ANSI.sub("", proc.stdout + proc.stderr)
    errors = [
        line.split("|", 1)[1].strip()
        for line in out.splitlines()
        if line.split("|", 1)[0].strip() in ("ERROR", "CRITICAL")
    ]
    problems += [f"fmutool: {e}" for e in errors]
    if proc.returncode != 0 and not errors:
        problems.append(f"fmutool exited with status {proc.returncode}: {out.strip()[-2000:]}")
    return problems


# ---------------------------------------------------------------------- build
def build_fmu(
    script: Path,
    out_dir: Path,
    package_dirs: Sequence[Path] = (),
    *,
    check: bool = True,
    if_stale: bool = False,
    guard: bool = True,
) -> Path:
    """Build ``script`` with pythonfmu, post-process and (by default) validate the FMU.

    Parameters
    ----------
    script : Path
        Slave script defining one ``Fmi2Slave`` subclass (e.g. a ``GuardedSlave``).  Its file
        name must be unique among the FMUs loaded into one process.
    out_dir : Path
        Destination folder; receives ``<modelName>.fmu`` and ``<modelName>.fmu.sources.json``.
    package_dirs : sequence of Path
        Package folders (e.g. ``src/turbineshell``) copied into ``resources/``; their parents
        are put on ``PYTHONPATH`` while pythonfmu imports the script.
    check : bool
        Run :func:`validate` and raise :class:`BuildError` on any problem.
    if_stale : bool
        Return the existing FMU without rebuilding if :func:`is_stale` says it is current
        (needs the model name, so only works after one build created the stamp).
    guard : bool
        Install the FMI guard (:func:`install_guard`); False leaves pythonfmu's binary
        alone, which only serves to reproduce what the guard prevents.

    Returns
    -------
    Path
        The built FMU.
    """
    script, out_dir = Path(script).resolve(), Path(out_dir).resolve()
    package_dirs = [Path(p).resolve() for p in package_dirs]
    if not script.is_file():
        raise BuildError(f"slave script {script} does not exist")
    sources = fmu_sources(script, package_dirs, guard=guard)
    if if_stale:
        for stamp in out_dir.glob("*.fmu.sources.json"):
            try:
                info = json.loads(stamp.read_text())
            except ValueError:
                continue
            fmu = stamp.with_name(stamp.name[: -len(".sources.json")])
            if info.get("script") == script.name and not is_stale(fmu, sources):
                return fmu
    digest = sources_hash(sources)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(p.parent) for p in package_dirs] + [env.get("PYTHONPATH", "")]
    ).rstrip(os.pathsep)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    with tempfile.TemporaryDirectory(prefix="fmubuild_") as tmp:
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", tmp,
               *PYTHONFMU_OPTIONS, *map(str, package_dirs)]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp)
        built = list(Path(tmp).glob("*.fmu"))
        if proc.returncode != 0 or len(built) != 1:
            raise BuildError(
                f"pythonfmu build of {script} failed (exit {proc.returncode}):\n"
                f"{proc.stdout}{proc.stderr}"
            )
        postprocess_fmu(built[0])
        if guard:
            install_guard(built[0])
        target = out_dir / built[0].name
        shutil.move(str(built[0]), target)
    stamp = {"sha256": digest, "script": script.name, "sources": [str(s) for s in sources]}
    _stamp_path(target).write_text(json.dumps(stamp, indent=1) + "\n")
    if check:
        problems = validate(target)
        if problems:
            _stamp_path(target).unlink()
            raise BuildError(f"{target} failed validation:\n  " + "\n  ".join(problems))
    return target


# ---------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the process exit status."""
    parser = argparse.ArgumentParser(prog="python -m turbineshell.fmu.build")
    sub = parser.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="build, post-process and validate an FMU")
    b.add_argument("script", type=Path)
    b.add_argument("-o", "--out-dir", type=Path, required=True)
    b.add_argument("-p", "--package-dir", type=Path, action="append", default=[],
                   help="package folder to bundle into resources/ (repeatable)")
    b.add_argument("--if-stale", action="store_true", help="skip if sources are unchanged")
    b.add_argument("--no-check", action="store_true", help="skip validation")
    b.add_argument("--no-guard", action="store_true",
                   help="leave pythonfmu's binary without the FMI guard (to reproduce "
                        "pythonfmu's own behaviour, e.g. its exit-time abort)")
    v = sub.add_parser("validate", help="run fmpy validate_fmu and fmutool -check")
    v.add_argument("fmus", type=Path, nargs="+")
    args = parser.parse_args(argv)
    try:
        if args.cmd == "build":
            fmu = build_fmu(args.script, args.out_dir, args.package_dir,
                            check=not args.no_check, if_stale=args.if_stale,
                            guard=not args.no_guard)
            print(fmu)
            return 0
        status = 0
        for fmu in args.fmus:
            problems = validate(fmu)
            for p in problems:
                print(f"{fmu}: {p}", file=sys.stderr)
            print(f"{fmu}: {'FAILED' if problems else 'OK'}")
            status |= bool(problems)
        return status
    except (BuildError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
