# Sourced by tools/setup-*.sh: a native shared library taken from its official PyPI wheel.
#
# A wheel is a zip, so no venv is needed: pip downloads it, Python's zipfile (no unzip tool on a
# fresh machine) extracts the library and its licences into a per-user cache outside the clone
# keyed by version, an unversioned symlink gives the name loaders expect, and the cache dir is
# linked into the repo (gitignored). Idempotent and quiet when already done; prints the repo
# link dir (absolute) on stdout as the last line.
#
# Env: ACE_CACHE   cache root (default: $HOME/.cache/ace)
#      PYTHON      python interpreter with pip (default: python3)

# wheel_library TAG PACKAGE VERSION MEMBER LINK_NAME LINK_DIR LICENCE_PREFIX...
#   TAG             name in messages (e.g. setup-mujoco)
#   MEMBER          the library's path inside the wheel, e.g. mujoco/libmujoco.so.3.17.0
#   LINK_NAME       the unversioned name beside it in the cache, e.g. libmujoco.so
#   LINK_DIR        <repo>/... to link to the cache dir
#   LICENCE_PREFIX  wheel members whose names start with one of these are kept under licenses/
wheel_library() {
    local tag="$1" package="$2" version="$3" member="$4" link_name="$5" link_dir="$6"
    shift 6
    local python="${PYTHON:-python3}"
    local cache_dir="${ACE_CACHE:-$HOME/.cache/ace}/$package-$version"
    local lib_file
    lib_file="$(basename "$member")"
    die() { echo "$tag: error: $*" >&2; exit 1; }
    log() { echo "$tag: $*" >&2; }

    mkdir -p "$cache_dir"
    if [[ ! -s "$cache_dir/$lib_file" ]]; then
        "$python" -m pip --version >/dev/null 2>&1 || die "'$python -m pip' is not available"
        local wheel_dir="$cache_dir/wheel"
        mkdir -p "$wheel_dir"
        shopt -s nullglob
        local wheels=("$wheel_dir"/"$package"-"$version"-*.whl)
        if (( ${#wheels[@]} == 0 )); then
            log "downloading the $package==$version wheel with pip ..."
            local pip_log
            pip_log="$(mktemp)"
            if ! "$python" -m pip download --quiet --disable-pip-version-check --no-deps \
                    --only-binary=:all: "$package==$version" -d "$wheel_dir" >"$pip_log" 2>&1; then
                cat "$pip_log" >&2
                rm -f "$pip_log"
                die "pip could not download $package==$version (needs access to the Python package index; see output above)"
            fi
            rm -f "$pip_log"
            wheels=("$wheel_dir"/"$package"-"$version"-*.whl)
            (( ${#wheels[@]} > 0 )) || die "pip succeeded but no $package-$version-*.whl in $wheel_dir"
        fi
        "$python" - "${wheels[0]}" "$cache_dir" "$member" "$@" <<'PY' || die "could not extract $member from ${wheels[0]}"
import os, shutil, sys, zipfile
wheel, cache, member, *licence_prefixes = sys.argv[1:]
lib = os.path.basename(member)
with zipfile.ZipFile(wheel) as z:
    tmp = os.path.join(cache, lib + ".partial")
    with z.open(member) as src, open(tmp, "wb") as dst:
        shutil.copyfileobj(src, dst)
    os.replace(tmp, os.path.join(cache, lib))  # atomic: a half-written library is never seen
    # The licences travel with the binary.
    lic = os.path.join(cache, "licenses")
    os.makedirs(lic, exist_ok=True)
    for name in z.namelist():
        if name.endswith("/") or not any(name.startswith(p) for p in licence_prefixes):
            continue
        with z.open(name) as src, open(os.path.join(lic, os.path.basename(name)), "wb") as dst:
            shutil.copyfileobj(src, dst)
PY
        log "extracted $lib_file into $cache_dir"
    fi

    if [[ "$(readlink "$cache_dir/$link_name" 2>/dev/null || true)" != "$lib_file" ]]; then
        ln -sfn "$lib_file" "$cache_dir/$link_name"
    fi

    mkdir -p "$(dirname "$link_dir")"
    if [[ -L "$link_dir" ]]; then
        [[ "$(readlink "$link_dir")" == "$cache_dir" ]] || ln -sfn "$cache_dir" "$link_dir"
    elif [[ -e "$link_dir" ]]; then
        die "$link_dir exists and is not a symlink; remove it and rerun"
    else
        ln -s "$cache_dir" "$link_dir"
    fi

    [[ -s "$link_dir/$link_name" ]] || die "$link_dir/$link_name is missing after setup"
    echo "$link_dir"
}
