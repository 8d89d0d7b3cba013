#!/usr/bin/env bash
# Everything the GPU machine needs from this CPU machine, in one command from a fresh checkout: the wheels as four
# chunks (../shared/device/pack.sh, CHUNK_MB = 44 MiB each at most, so that each fits a call with the ~15 MiB tree
# and a margin: the tool refused 51 MiB beside it), Warp's CPU compiler, which pack.sh leaves out
# (.device/clang/warp-clang.so.xz, 18 MiB: Newton colours the assembly scene's collision shapes with a CPU kernel,
# even on a GPU; it travels with the small last chunk), and the sm_90 Warp kernel cache of HEAD
# (tools/device/kernel_cache.py, in a venv with the device's Warp 1.19.0), all under .device/ (git-ignored). The
# pack and the cache run side by side (the pack's xz uses every core, the cache's build one): 7–9 minutes on 2 cores,
# up to 11 with a new venv. Says which call would carry more than 60 MiB; prints the calls, with HEAD's hash.
#
#   bash tools/device/prepare.sh            # AOT_VENV (default /tmp/aotvenv) is made once and kept
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
venv=${AOT_VENV:-/tmp/aotvenv}
log=$(mktemp -d)
kcache_tmp=$log/kcache

if [[ ! -x $venv/bin/python ]] || ! "$venv/bin/python" -c "import warp; assert warp.__version__ == '1.19.0'" 2>/dev/null; then
  echo "prepare: making $venv (torch==2.13.0, this tree, warp-lang==1.19.0)"
  python3 -m venv "$venv"
  { "$venv/bin/pip" install -q torch==2.13.0 && "$venv/bin/pip" install -q -e . warp-lang==1.19.0; } >"$log/venv.txt" 2>&1 \
    || { echo "prepare: the venv's install failed:"; tail -n 5 "$log/venv.txt"; exit 1; }
fi

echo "prepare: packing the wheels (log $log/pack.txt) and building the kernel cache (log $log/kcache.txt) at once"
CHUNK_MB=${CHUNK_MB:-44} bash ../shared/device/pack.sh pytest pluggy iniconfig packaging gitpython gitdb smmap \
  newton-usd-schemas >"$log/pack.txt" 2>&1 &
pack=$!
OMP_NUM_THREADS=1 "$venv/bin/python" tools/device/kernel_cache.py --out "$kcache_tmp" >"$log/kcache.txt" 2>&1 &
kcache=$!
failed=0
wait "$pack" || { echo "prepare: pack.sh failed:"; grep -v "^WARNING: Location" "$log/pack.txt" | tail -n 5; failed=1; }
wait "$kcache" || { echo "prepare: kernel_cache.py failed:"; tail -n 5 "$log/kcache.txt"; failed=1; }
((failed)) && exit 1
mkdir -p .device/kcache && cp "$kcache_tmp"/kcache.tar.xz* .device/kcache/  # (pack.sh empties .device/ first)
cache=${ARM_WARP_DEVICE_CACHE:-$HOME/.cache/arm_warp-device}
clang=$cache/slim/warp-clang.so.xz
warp_whl=$(ls "$cache"/wheels/warp_lang-*.whl | head -n 1)
if [[ ! -f $clang || $clang -ot $warp_whl ]]; then
  echo "prepare: compressing Warp's warp-clang.so (~2 minutes, once)"
  unzip -p "$warp_whl" warp/bin/warp-clang.so | xz -T0 -9 -c >"$clang.part" && mv "$clang.part" "$clang"
fi
mkdir -p .device/clang && cp "$clang" .device/clang/
tail -n 1 "$log/kcache.txt"

tree_bytes=$(git ls-files -z | du -cb --files0-from=- 2>/dev/null | tail -n 1 | cut -f 1) || true  # (a deleted file: still a total)
tree_bytes=${tree_bytes:-0}
chunks=(.device/c[0-9]*)  # (not .device/clang)
last=${chunks[-1]}
bytes() { du -sb --apparent-size "$1" | cut -f 1; }
echo "prepare: $(du -sm .device/c[0-9]* .device/clang .device/kcache | awk '{printf "%s %s MiB, ", $2, $1}')tree $((tree_bytes >> 20)) MiB (a call carries 64)"
for c in "${chunks[@]}"; do  # (the last chunk travels with Warp's CPU compiler and the kernel cache)
  carried=$((tree_bytes + $(bytes "$c")))
  [[ $c == "$last" ]] && carried=$((carried + $(bytes .device/clang) + $(bytes .device/kcache)))
  ((carried <= 60 << 20)) || echo "prepare: the call that carries $c would carry $((carried >> 20)) MiB, more than 60 (64 less a margin): pack with a smaller CHUNK_MB"
done
commit=$(git rev-parse HEAD)
[[ -z $(git status --porcelain --untracked-files=no) ]] || echo "prepare: the tree has uncommitted changes; commit them, or the cache and the hash below do not match what travels"
echo
echo "The calls, back to back (a warm machine waits ~30 s):"
for c in "${chunks[@]}"; do
  [[ $c == "$last" ]] && break
  echo "  carry [\"$c\"]: mkdir -p ~/.arm_warp-device && cp $c/part* ~/.arm_warp-device/"
done
echo "  carry [\"$last\", \".device/clang\", \".device/kcache\"]: mkdir -p ~/.arm_warp-device && cp $last/part* ~/.arm_warp-device/ && cp .device/clang/warp-clang.so.xz ~/.arm_warp-device/ && source $last/install.sh && export ARM_WARP_COMMIT=$commit && bash tools/device/run.sh kcache STAGE ..."
echo "  later: source ~/.arm_warp-device/env.sh && export ARM_WARP_COMMIT=$commit && bash tools/device/run.sh STAGE ..."
