"""The ``unav`` command (:mod:`unav_core.cli`): no library import before a command runs, clear errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from unav_core.cli import main


def test_the_command_line_imports_no_library_until_a_command_runs():
    code = ("import sys, unav_core.cli; heavy = {'torch', 'pandas', 'numpy', 'gymnasium'} & set(sys.modules); "
            "assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(("argv", "message"), [
    (["estimate", "--profile", "smoke", "--budget-methods", "nope"], "unknown method 'nope'"),
    (["estimate", "--profile", "smoke", "--budget-methods", "astar"], "astar is a planner"),
])
def test_clear_errors(argv, message, capsys):
    assert main(argv) == 1
    assert message in capsys.readouterr().err
