"""Every Python block of the README, and of the documentation pages written as whole programs,
runs as written, in a temporary folder (what it writes stays there).

Each block runs as its own script (a batch's worker processes import the script that
started them, so a block is a program of its own). The README's blocks run from an empty
folder; a documentation page's blocks, like its commands, run "from the repository's
folder": the temporary folder has a link to ``configs/``. Each page's block is a test of its
own, in a folder of its own.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Pages whose blocks are whole programs (the other pages' blocks are fragments that name
#: a robot, a log or a folder of the reader's: docs/control.md, docs/identification.md).
PAGES = ("docs/therapists.md", "docs/planning.md")


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a Markdown file, in order."""
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), flags=re.S | re.M)


def _run(blocks: list[str], folder: Path, first: int = 1) -> None:
    """Run the blocks in order in ``folder``, each as its own script (numbered from ``first``)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for k, code in enumerate(blocks, start=first):
        script = folder / f"block{k}.py"
        script.write_text(code)
        proc = subprocess.run([sys.executable, str(script)], cwd=folder, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"block {k}:\n{code}\n{proc.stderr[-3000:]}"


def test_the_readme_python_blocks_run_as_written(tmp_path: Path) -> None:
    blocks = python_blocks(ROOT / "README.md")
    assert len(blocks) >= 2
    _run(blocks, tmp_path)
    assert (tmp_path / "out" / "plan" / "plan.csv").is_file()  # written where it runs


#: Every block of every page: one test each, each in a folder of its own (a block is a whole
#: program and needs nothing an earlier block wrote), so that the suite's workers share them.
PAGE_BLOCKS = [(page, k) for page in PAGES
               for k in range(1, len(python_blocks(ROOT / page)) + 1)]


def test_every_page_has_python_blocks() -> None:
    assert {page for page, _ in PAGE_BLOCKS} == set(PAGES)


@pytest.mark.slow
@pytest.mark.parametrize("page, k", PAGE_BLOCKS, ids=[f"{p}-block{k}" for p, k in PAGE_BLOCKS])
def test_the_documentation_python_blocks_run_as_written(page: str, k: int,
                                                         tmp_path: Path) -> None:
    block = python_blocks(ROOT / page)[k - 1]
    (tmp_path / "configs").symlink_to(ROOT / "configs", target_is_directory=True)
    _run([block], tmp_path, first=k)
