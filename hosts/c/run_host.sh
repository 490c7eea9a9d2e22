#!/usr/bin/env bash
# Run the C host (hosts/c/fmi2_host) on a pythonfmu FMU with the preload recipe
# of one Python interpreter, so nobody has to guess LD_PRELOAD and PYTHONPATH.
#
#   hosts/c/run_host.sh FMU [fmi2_host options ...]   FMU: an .fmu file or an unzipped FMU dir
#   hosts/c/run_host.sh --print-env                   print the two exports (eval-able)
#
# Environment:
#   PYTHON     interpreter whose libpython and site-packages (with numpy) are used
#              (default: python3 on PATH; use the one the project is installed in)
#   FMI2_HOST  host binary (default: fmi2_host next to this script, built with make if missing)
#
# LD_PRELOAD = <LIBDIR>/<INSTSONAME or LDLIBRARY> of $PYTHON (the pythonfmu binary does
# not link libpython), PYTHONPATH = its site-packages (the embedded interpreter does not
# see a virtual environment's site-packages, only the base installation's). An .fmu is
# unzipped with Python's zipfile into a temporary directory that is removed afterwards.
# Exit status: the host's (see README.md); 3 if the recipe cannot be computed.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
PYTHON=${PYTHON:-python3}

recipe=$("$PYTHON" - <<'PY'
import os, sys, sysconfig
libdir = sysconfig.get_config_var("LIBDIR") or ""
names = [sysconfig.get_config_var(k) for k in ("INSTSONAME", "LDLIBRARY")]
libs = [os.path.join(libdir, n) for n in names if n and ".so" in n]  # not a static .a
libs = [p for p in libs if os.path.isfile(p)]
if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not libs:
    sys.exit(f"run_host.sh: {sys.executable} has no shared libpython to preload (built without "
             f"--enable-shared? LIBDIR={libdir}, LDLIBRARY={names[1]}); use a Python with one")
try:
    import numpy
except ImportError:
    sys.exit(f"run_host.sh: numpy is not installed for {sys.executable}; the FMUs need it")
paths = sysconfig.get_paths()
site = []
for key in ("platlib", "purelib"):
    if paths[key] not in site:
        site.append(paths[key])
print(libs[0])
print(os.pathsep.join(site))
PY
) || exit 3
libpython=$(sed -n 1p <<<"$recipe")
sitepkgs=$(sed -n 2p <<<"$recipe")
preload="$libpython${LD_PRELOAD:+ $LD_PRELOAD}"
pythonpath="$sitepkgs${PYTHONPATH:+:$PYTHONPATH}"

if [[ "${1:-}" == "--print-env" ]]; then
    printf 'export LD_PRELOAD=%q\nexport PYTHONPATH=%q\n' "$preload" "$pythonpath"
    exit 0
fi
if [[ $# -lt 1 ]]; then
    echo "usage: $0 FMU [fmi2_host options ...] | --print-env" >&2
    exit 2
fi
fmu=$1
shift

host=${FMI2_HOST:-$here/fmi2_host}
if [[ -z "${FMI2_HOST:-}" && ! -x "$host" ]]; then
    make -s -C "$here" fmi2_host >&2
fi
if [[ ! -x "$host" ]]; then
    echo "$0: host binary $host not found (build it: make -C $here)" >&2
    exit 3
fi

if [[ -d "$fmu" ]]; then
    dir=$fmu
elif [[ -f "$fmu" ]]; then
    dir=$(mktemp -d "${TMPDIR:-/tmp}/fmi2_host.XXXXXX")
    trap 'rm -rf "$dir"' EXIT
    "$PYTHON" -c 'import sys, zipfile; zipfile.ZipFile(sys.argv[1]).extractall(sys.argv[2])' \
        "$fmu" "$dir" || exit 3
else
    echo "$0: $fmu is neither an .fmu file nor an FMU directory" >&2
    exit 3
fi

set +e
LD_PRELOAD=$preload PYTHONPATH=$pythonpath "$host" "$@" "$dir"
status=$?
set -e
exit "$status"
