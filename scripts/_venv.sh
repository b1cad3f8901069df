# Sourced by the other scripts: create (or reuse) the project's virtual environment in .venv
# and install kincal into it with the dependency groups named in KINCAL_GROUPS.
# Debian's python3 is preferred, with --system-site-packages, so that Debian's ROS 1 (rospy,
# installed by apt into /usr/lib/python3/dist-packages) is importable from the venv when present.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
if [ ! -x "$venv/bin/python" ]; then
    if [ -x /usr/bin/python3 ] && /usr/bin/python3 -c 'import venv, ensurepip' 2>/dev/null; then
        /usr/bin/python3 -m venv --system-site-packages "$venv"
    else
        python3 -m venv "$venv"
    fi
fi
stamp="$venv/.kincal-installed"
want="$(cat "$root/pyproject.toml" "$root/constraints.txt" | sha256sum | cut -c1-16) ${KINCAL_GROUPS:-}"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    "$venv/bin/python" -m pip install --quiet --upgrade "pip>=25.1"
    # constraints.txt pins every package to the versions the suite and docs/study.md were made with
    args=(-c "$root/constraints.txt" -e "$root[bag,urdf,dask]")
    for g in ${KINCAL_GROUPS:-}; do args+=(--group "$root/pyproject.toml:$g"); done
    "$venv/bin/python" -m pip install --quiet "${args[@]}"
    # numba's kernels for this machine, into its cache: the first real run compiles nothing
    # (a failure costs speed only: the first run compiles them; tests/test_precompile.py checks
    # the command itself)
    echo "kincal compile: compiling the numba kernels once for this install (about 5 s)" >&2
    if ! OPENBLAS_NUM_THREADS=1 "$venv/bin/kincal" compile > /dev/null; then
        echo "warning: kincal compile failed; the first kincal run compiles the kernels" >&2
    fi
    echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export MPLBACKEND=Agg
