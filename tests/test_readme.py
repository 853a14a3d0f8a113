"""Every Python snippet in the README runs as written (from the repository root)."""
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SNIPPETS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_python_snippets():
    assert len(SNIPPETS) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_readme_snippet_runs(index, tmp_path, monkeypatch):
    # Run where the README's relative paths resolve (assets/), writing data under a temp folder.
    monkeypatch.chdir(ROOT)
    code = SNIPPETS[index].replace('"data/', f'"{tmp_path}/')
    exec(compile(code, f"README snippet {index}", "exec"), {"__name__": "__readme__"})
