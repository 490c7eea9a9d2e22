#!/usr/bin/env bash
# Build and validate every FMU into build/fmus/ (or $TURBINESHELL_FMU_DIR).
# Idempotent: an FMU whose sources are unchanged is not rebuilt (use --force).
# Fails loudly: any pythonfmu or validation error exits non-zero.
set -euo pipefail
cd "$(dirname "$0")"
exec "${PYTHON:-python}" -m orchestration.interop.build "$@"
