"""What a run records of where it came from (``eval.provenance``)."""


def test_provenance_names_the_changed_source_files(tmp_path, monkeypatch):
    """``dirty`` lists what ``git status`` reports under the source folders, and None outside git."""
    import subprocess

    from eval import provenance

    class Done:
        returncode, stdout = 0, " M eval/cli.py\n?? stl/new.py\n"

    monkeypatch.setattr(subprocess, "run", lambda argv, **kw: Done())
    assert provenance.dirty() == ["eval/cli.py", "stl/new.py"]
    Done.returncode = 128  # not a git checkout
    assert provenance.dirty() is None
