"""The command line from a test: ``run`` (exit 0, stdout back) and ``refused`` (exit 2 and one ``psd: error:`` line
on stderr, back), through ``viewer.commands.main.main``, the entry point's own function."""

from __future__ import annotations

from viewer.commands.main import main


def run(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def refused(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and err.startswith("psd: error: "), (code, out, err)
    return err
