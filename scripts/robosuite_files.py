"""Print the robosuite files a task's environment needs, relative to robosuite's parent folder:
its code and model descriptions, and of its meshes and textures only those the task's compiled
model loads (about 50 of robosuite's 530 MB for the Can task). ``scripts/pack_gpu.sh`` packs them.

    python scripts/robosuite_files.py [--task can]
"""

import argparse
import os
import re

import robosuite

from eval.tasks import get_task


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="can")
    args = p.parse_args()
    env = get_task(args.task).make_env()
    env.reset(0)
    xml = env.env.sim.model.get_xml()
    root = os.path.dirname(robosuite.__file__)
    parent = os.path.dirname(root)
    loaded = {os.path.normpath(f) for f in re.findall(r'file="([^"]+)"', xml)}
    out = []
    for d, _, files in os.walk(root):
        if "__pycache__" in d:
            continue
        for f in files:
            path = os.path.join(d, f)
            assets = os.sep + os.path.join("models", "assets") + os.sep
            if assets not in path or f.endswith((".xml", ".json")) or os.path.normpath(path) in loaded:
                out.append(os.path.relpath(path, parent))
    print("\n".join(sorted(out)))


if __name__ == "__main__":
    main()
