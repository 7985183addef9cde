"""Every string the dashboard writes comes from its catalogue (frontend/src/i18n/en.json):
no JSX text, JSX string literal or user-facing attribute (title, aria-label, placeholder,
alt, a chart's labels) with letters is written in a .tsx file, and every key the sources
ask the catalogue for is in it. frontend/scripts/check-i18n.mjs reads the sources with
the TypeScript parser; this test runs it (no browser)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from typing import Any

from backend.launch import ROOT
from tests.conftest import require

FRONTEND = ROOT / "frontend"
SCRIPT = FRONTEND / "scripts/check-i18n.mjs"
CATALOGUE = FRONTEND / "src/i18n/en.json"

# Files whose literals are not yet in the catalogue, each with its reason. Keep it short.
ALLOWED: dict[str, str] = {
    # helper H16's page, moving its strings to the catalogue's "studies" group
    "pages/StudiesPage.tsx": "owned by the studies work (issue 16); not yet catalogued",
}


def _literals() -> list[dict[str, Any]]:
    node = shutil.which("node")
    require("node", node is not None, "node is not installed")
    require(
        "typescript",
        (FRONTEND / "node_modules/typescript").exists(),
        "frontend/node_modules is not installed",
    )
    assert node is not None
    out = subprocess.run(
        [node, str(SCRIPT)], capture_output=True, text=True, check=True, cwd=FRONTEND
    )
    found: list[dict[str, Any]] = json.loads(out.stdout)
    return found


def test_no_user_facing_literal_outside_the_catalogue() -> None:
    found = _literals()
    stray = [f"{f['file']}:{f['line']}: {f['text']!r}" for f in found if f["file"] not in ALLOWED]
    assert not stray, "\n".join(stray)


def test_the_scanner_finds_text_attributes_and_literals() -> None:
    # the allow-listed page has literals of each kind: the scanner sees them (it is not
    # passing because it reads nothing)
    found = [f for f in _literals() if f["file"] in ALLOWED]
    assert found, "the allow-list has nothing left to allow: remove its entries"


def _has(catalogue: dict[str, Any], key: str) -> Any:
    node: Any = catalogue
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def test_every_key_the_sources_use_is_in_the_catalogue() -> None:
    catalogue = json.loads(CATALOGUE.read_text(encoding="utf-8"))
    static = re.compile(r"""\b(?:t|tr|i18n\.t)\(\s*"([A-Za-z0-9_]+(?:\.[A-Za-z0-9_]+)+)"[,)]""")
    # t(`group.sub.${value}`): the prefix must be a group of the catalogue
    dynamic = re.compile(r"""\b(?:t|tr|i18n\.t)\(\s*`([A-Za-z0-9_.]+)\.\$\{""")
    missing: list[str] = []
    sources = sorted((FRONTEND / "src").rglob("*.ts*"))
    assert sources
    for path in sources:
        text = path.read_text(encoding="utf-8")
        name = path.relative_to(FRONTEND / "src")
        for key in static.findall(text):
            if not isinstance(_has(catalogue, key), str):
                missing.append(f"{name}: {key}")
        for prefix in dynamic.findall(text):
            if not isinstance(_has(catalogue, prefix), dict):
                missing.append(f"{name}: {prefix}.*")
    assert not missing, "\n".join(missing)
