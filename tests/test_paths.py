"""Every path the documents cite exists: README.md, RESULTS.md, DEVELOPERS.md, the READMEs under
benchmarks/, checkpoints/ and eval/tasks/, and the docstrings of the packages. A path is a word
in backticks, or a markdown link, that starts with one of the tree's folders; paths a command
writes (``runs/``, ``.gpu/``, a name with a placeholder) are not cited files. A run's
``episodes.jsonl`` (and a gradient comparison's ``rows.jsonl``) is committed packed
(``.jsonl.gz``, which every reader takes by either name)."""

import ast
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("results/", "benchmarks/", "scripts/", "eval/", "diffsim_guide/", "learned_wm/", "stl/", "tests/",
           "checkpoints/", "data/", ".ci/")
DOCS = ("README.md", "RESULTS.md", "DEVELOPERS.md", "benchmarks/README.md", "checkpoints/README.md", "eval/tasks/README.md")
PATH = re.compile(r"`([^`\s]+)`|\]\(([^)\s]+)\)")
PLACEHOLDER = re.compile(r"[A-Z]{2,}|<|\*|\{|\$")


def _cited(text: str) -> set[str]:
    out = set()
    for m in PATH.finditer(text):
        p = (m.group(1) or m.group(2)).rstrip(".,;:)")
        p = p.split("::")[0].split("#")[0]
        if not p.startswith(FOLDERS) or PLACEHOLDER.search(p) or "runs/" in p:
            continue
        if p.startswith("data/") and "." not in Path(p).name:  # a group inside an HDF5 file (data/demo_0)
            continue
        out.add(p)
    return out


def _written_by_a_command(p: str) -> bool:
    """A path git ignores is one a command writes (the demonstrations' HDF5, a run's output)."""
    out = subprocess.run(["git", "check-ignore", "-q", p], cwd=ROOT, capture_output=True)
    return out.returncode == 0


def _docstrings() -> dict[str, str]:
    out = {}
    for package in ("diffsim_guide", "learned_wm", "stl", "eval", "benchmarks", "scripts"):
        for f in (ROOT / package).rglob("*.py"):
            tree = ast.parse(f.read_text())
            docs = [ast.get_docstring(n) or "" for n in ast.walk(tree)
                    if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
            out[str(f.relative_to(ROOT))] = "\n".join(docs)
    return out


def test_every_cited_path_exists():
    sources = {name: (ROOT / name).read_text() for name in DOCS if (ROOT / name).exists()}
    sources.update(_docstrings())
    cited = {(src, p) for src, text in sources.items() for p in _cited(text)}
    def there(p: str) -> bool:
        return (ROOT / p).exists() or (p.endswith(".jsonl") and (ROOT / (p + ".gz")).exists())

    missing = sorted((src, p) for src, p in cited if not there(p) and not _written_by_a_command(p))
    assert not missing, "cited paths that do not exist:\n" + "\n".join(f"  {src}: {p}" for src, p in missing)


def test_no_committed_result_names_a_machine_path():
    files = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    found = []
    for f in files:
        if f.endswith((".txt", ".log", ".json", ".md", ".csv")):
            text = (ROOT / f).read_text(errors="replace")
            found += [f"{f}: {p}" for p in ("/root/", "/work/", "/tmp/", "/home/") if p in text]
    assert not found, "machine paths in committed results:\n" + "\n".join(found[:20])
