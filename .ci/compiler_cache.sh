# Sourced by bootstrap.sh, sanitize.sh and fuzz.sh: sets `launcher`, the CMake options that put
# ccache in front of the compilers when it is installed (bootstrap.sh installs it). The cache
# lives outside the clone (~/.cache/ccache, up to CCACHE_MAXSIZE, default here 12 GB), so a
# later run on the same machine compiles only what changed; it is keyed by the preprocessed
# source, the compiler and every flag, so a hit is the object the compiler would have written.
# A machine without a cache simply compiles everything. TREECAGE_CCACHE=0 turns it off.
# CI builds each stop in a fresh clone at some path: CCACHE_BASEDIR makes the paths inside the
# clone relative in what ccache hashes, and CCACHE_NOHASHDIR leaves the build directory out of
# it, so another clone's objects are hits too (a compile flag that holds an absolute path, such
# as a test's data directory, still differs, and that object is compiled again).
# Only with a cache directory it can write (a user without a home compiles without it).
launcher=()
if [ "${TREECAGE_CCACHE:-1}" != 0 ] && command -v ccache >/dev/null 2>&1; then
    cache_dir=$(ccache --get-config cache_dir 2>/dev/null || true)
    if [ -n "$cache_dir" ] && mkdir -p "$cache_dir" 2>/dev/null && [ -w "$cache_dir" ]; then
        export CCACHE_MAXSIZE=${CCACHE_MAXSIZE:-12G}
        export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$root}
        export CCACHE_NOHASHDIR=${CCACHE_NOHASHDIR:-true}
        launcher=(-DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
    fi
fi
