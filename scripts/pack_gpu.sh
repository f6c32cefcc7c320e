#!/bin/bash
# What the GPU machine lacks for a whole evaluation beyond ../shared/gpu/pack.sh's packages
# (warp-lang, mujoco, mujoco-warp): robosuite with only the task's assets, diffusers and
# termcolor, for its Python 3.12, as xz parts of at most PART (default 40M) under .gpu/; and
# mujoco-mjx with trimesh as .gpu/mjx-aa (there: xz -dc /tmp/gpu/mjx-aa | tar -C /tmp -xf -).
# Usage, in the project's root, with the venv active: scripts/pack_gpu.sh -> .gpu/extra-aa, ...
# On the GPU machine, with every part of both packs copied into /tmp/gpu (DEVELOPERS.md):
#   cat /tmp/gpu/part-* | xz -d | tar -C /tmp -xf -; cat /tmp/gpu/extra-* | xz -d | tar -C /tmp -xf -
#   export PYTHONPATH=/tmp/site:$PWD:$PYTHONPATH
# If scripts/warp_aot.py has compiled the GPU kernels here, they go too, as .gpu/warpcache.tar.xz
# (about 2 MB); there: mkdir -p ~/.cache/warp && tar -C ~/.cache/warp -xJf .gpu/warpcache.tar.xz
set -eu
out=.gpu
grep -qx '/.gpu/' .git/info/exclude 2>/dev/null || echo '/.gpu/' >> .git/info/exclude
mkdir -p "$out"
rm -rf "$out/extra" "$out"/extra-* && mkdir -p "$out/extra/site" "$out/extra/whl"
site=$(python -c 'import os, robosuite; print(os.path.dirname(os.path.dirname(robosuite.__file__)))')
python scripts/robosuite_files.py 2>/dev/null > "$out/extra/files.txt"
tar -C "$site" -cf - -T "$out/extra/files.txt" | tar -C "$out/extra/site" -xf -
python -m pip download -q --no-deps --only-binary=:all: -d "$out/extra/whl" \
  "diffusers==$(python -c 'import diffusers; print(diffusers.__version__)')" termcolor
for w in "$out"/extra/whl/*.whl; do python -m zipfile -e "$w" "$out/extra/site"; done
tar -C "$out/extra" -cf - site | xz -T2 -6 | split -b "${PART:-40M}" - "$out/extra-"
rm -rf "$out/extra"
# MJX (mujoco-mjx and trimesh, pure Python; the machine has JAX) -> .gpu/mjx-aa
rm -rf "$out/mjx" && mkdir -p "$out/mjx/site" "$out/mjx/whl"
python -m pip download -q --no-deps --only-binary=:all: -d "$out/mjx/whl" mujoco-mjx==3.9.0 trimesh
for w in "$out"/mjx/whl/*.whl; do python -m zipfile -e "$w" "$out/mjx/site"; done
tar -C "$out/mjx" -cf - site | xz -T2 -6 > "$out/mjx-aa" && rm -rf "$out/mjx"
cache=$(python -c 'import warp as wp; wp.config.quiet = True; wp.init(); print(wp.config.kernel_cache_dir)' 2>/dev/null | tail -1)
if [ -n "$cache" ] && ls "$cache"/*/*.sm*.cubin >/dev/null 2>&1; then
  (cd "$(dirname "$cache")" && find "$(basename "$cache")" \( -name '*.sm*.cubin' -o -name '*.meta' \) \
    | tar -cf - -T - | xz -T2 -6) > "$out/warpcache.tar.xz"
fi
ls -la "$out"
