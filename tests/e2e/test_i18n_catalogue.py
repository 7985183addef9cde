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
from pathlib import Path
from typing import Any

from backend.launch import ROOT
from tests.conftest import require

FRONTEND = ROOT / "frontend"
SCRIPT = FRONTEND / "scripts/check-i18n.mjs"
CATALOGUE = FRONTEND / "src/i18n/en.json"

# Files whose literals are not yet in the catalogue, each with its reason. Keep it short;
# an entry names a file that still has literals (test_the_allow_list_names_only_files_with_
# literals), so it goes once its file is clean. Empty: every .tsx file is catalogued.
ALLOWED: dict[str, str] = {}

#: A .tsx source with one literal of each kind the scanner reports, and text it must not
#: report (catalogue calls, a comparison, class names, a text without two letters).
FIXTURE = """
import { useTranslation } from "react-i18next";
export function Fixture({ on, n, role }: { on: boolean; n: number; role: string }) {
  const { t } = useTranslation();
  return (
    <div className="card stack" data-testid="fixture">
      <h1>Plain text</h1>
      <p>{"a literal child"}</p>
      <p>{on ? "when true" : "when false"}</p>
      <p>{on && "and then"}</p>
      <p>{role ?? "or else"}</p>
      <p>{`about ${n} left`}</p>
      <p>{role === "admin" ? t("fixture.admin") : t("fixture.other")}</p>
      <p>{n} / {n} · {"95 %"} · x</p>
      <input title="a title" aria-label={on ? "label on" : "label off"} placeholder="type here" />
      <img alt="a picture" src="x.png" />
      <Chart xLabel="time axis" caption={`caption of ${n}`} />
      <button type="button" aria-label={t("fixture.button")}>{t("fixture.button")}</button>
    </div>
  );
}
"""

#: What the scanner reports in FIXTURE: (line, text), in the order it reads them.
FIXTURE_LITERALS = [
    (6, "Plain text"),
    (7, "a literal child"),
    (8, "when true"),
    (8, "when false"),
    (9, "and then"),
    (10, "or else"),
    (11, "about left"),
    (14, "a title"),
    (14, "label on"),
    (14, "label off"),
    (14, "type here"),
    (15, "a picture"),
    (16, "time axis"),
    (16, "caption of"),
]


def _node() -> str:
    node = shutil.which("node")
    require("node", node is not None, "node is not installed")
    require(
        "typescript",
        (FRONTEND / "node_modules/typescript").exists(),
        "frontend/node_modules is not installed",
    )
    assert node is not None
    return node


def _scan(script: Path) -> list[dict[str, Any]]:
    """Run a copy of the scanner; it reads the ``src`` folder beside its ``scripts``."""
    out = subprocess.run(
        [_node(), str(script)], capture_output=True, text=True, check=True, cwd=script.parent
    )
    found: list[dict[str, Any]] = json.loads(out.stdout)
    return found


def _literals() -> list[dict[str, Any]]:
    return _scan(SCRIPT)


def test_no_user_facing_literal_outside_the_catalogue() -> None:
    found = _literals()
    stray = [f"{f['file']}:{f['line']}: {f['text']!r}" for f in found if f["file"] not in ALLOWED]
    assert not stray, "\n".join(stray)


def test_the_allow_list_names_only_files_with_literals() -> None:
    # an entry whose file is clean (or gone) allows nothing: it is removed, not kept
    found = {f["file"] for f in _literals()}
    stale = sorted(name for name in ALLOWED if name not in found)
    assert not stale, f"remove these clean files from ALLOWED: {stale}"


def test_the_scanner_finds_text_attributes_and_literals(tmp_path: Path) -> None:
    # the scanner itself, on a source with a literal of each kind: the clean tree above
    # passes because there is nothing to find, not because the scanner reads nothing
    _node()
    (tmp_path / "scripts").mkdir()
    (tmp_path / "src/pages").mkdir(parents=True)
    script = tmp_path / "scripts" / SCRIPT.name
    shutil.copyfile(SCRIPT, script)
    # the copy imports typescript from the frontend's own packages
    (tmp_path / "node_modules").symlink_to(FRONTEND / "node_modules", target_is_directory=True)
    (tmp_path / "src/pages/Fixture.tsx").write_text(FIXTURE.lstrip("\n"), encoding="utf-8")
    (tmp_path / "src/pages/util.ts").write_text('export const x = "not a .tsx file";\n')
    found = _scan(script)
    assert {f["file"] for f in found} == {"pages/Fixture.tsx"}
    assert [(f["line"], f["text"]) for f in found] == FIXTURE_LITERALS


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
