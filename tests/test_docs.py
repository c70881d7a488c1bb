"""The Python examples of the user-facing docs run as written (each document's ``python`` blocks in
order, in one namespace, from the repository root, as a reader pastes them into a session that has
``import pkmstiff`` and ``import numpy as np``)."""

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the documents whose examples are complete sessions (json-output.md uses placeholders such as
#: ROBOT, maps.md's out-of-core example writes 7 GB; test_links, test_paper and test_sweep run the
#: examples of their own docs)
DOCS = ["user-guide.md", "loaded-mode.md"]


@pytest.mark.parametrize("name", DOCS)
def test_python_examples_of_the_docs_run(name, monkeypatch):
    import pkmstiff

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / name).read_text(), re.S)
    assert blocks, f"docs/{name} has no python example"
    monkeypatch.chdir(ROOT)
    namespace = {}
    exec("import numpy as np\nimport pkmstiff", namespace)  # noqa: S102 - the docs' own examples
    try:
        for i, block in enumerate(blocks):
            exec(compile(block, f"docs/{name}, python block {i}", "exec"), namespace)  # noqa: S102
    finally:
        pkmstiff.set_backend(os.environ.get("PKMSTIFF_BACKEND", "auto"))  # a block may switch it
