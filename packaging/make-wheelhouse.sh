#!/usr/bin/env bash
# A hash-pinned offline wheelhouse for the vehicle (which has no network):
#
#   packaging/make-wheelhouse.sh [OUT_DIR] [PYTHON]      # on a machine with the index
#   # copy OUT_DIR to the vehicle, then there:
#   python3 -m venv /opt/gimbal-controller/venv
#   /opt/gimbal-controller/venv/bin/pip install --no-index --find-links OUT_DIR \
#       --require-hashes -r OUT_DIR/requirements.txt
#
# OUT_DIR (default ./wheelhouse) receives the project's wheel, every runtime dependency as
# a wheel (binary only: nothing is compiled on the vehicle), and requirements.txt with one
# `name==version --hash=sha256:...` line per file, so pip refuses any file that differs.
# PYTHON must be the vehicle's Python version on the vehicle's architecture (or pass
# pip's --platform/--python-version through PIP_DOWNLOAD_ARGS for another target).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=$(realpath -m "${1:-wheelhouse}")
PY=${2:-python3}
mkdir -p "$OUT"
rm -f "$OUT"/*.whl "$OUT/requirements.txt"
"$PY" -m pip wheel --quiet --no-deps -w "$OUT" .
WHEEL=$(ls "$OUT"/gimbal_hil-*.whl)
# shellcheck disable=SC2086
"$PY" -m pip download --quiet --only-binary=:all: -d "$OUT" ${PIP_DOWNLOAD_ARGS:-} "$WHEEL"
{
    echo "# hash-pinned: pip install --no-index --find-links . --require-hashes -r requirements.txt"
    for whl in "$OUT"/*.whl; do
        base=$(basename "$whl")
        name=${base%%-*}
        rest=${base#*-}
        version=${rest%%-*}
        echo "$name==$version --hash=sha256:$(sha256sum "$whl" | cut -d' ' -f1)"
    done
} > "$OUT/requirements.txt"
echo "wheelhouse: $(ls "$OUT"/*.whl | wc -l) wheels, $(du -sh "$OUT" | cut -f1), $OUT/requirements.txt"
