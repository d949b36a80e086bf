"""What docs/architecture.md promises about the sources, beyond the import rules.

- Comments cite sections of docs/architecture.md by name, and every cited section exists; no
  comment cites a numbered "contract" (no document defines one).
- The wire names of estimators, strategies and noise modes are listed in ``uqvla.names`` only
  (docs/architecture.md "Formats and their owners"): no other product module spells out three
  or more of one kind in a tuple, list, set or message string.
- The round manifest's format id is spelled once (``uqvla.round_manifest``).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from uqvla.names import ESTIMATORS, NOISE_MODES, STRATEGIES
from uqvla.round_manifest import MANIFEST_FORMAT

REPO = Path(__file__).resolve().parents[1]
PRODUCT = ("service", "clients", "sim_worker", "scripts")
ARCHITECTURE = REPO / "docs" / "architecture.md"
# where a hand-kept list is the point: the report order of the estimators (asserted there to
# be the same set as ESTIMATORS)
ORDERINGS = {("service/uqvla/controller/config.py", "REPORT_ESTIMATORS")}


def _sources(*suffixes: str) -> list[Path]:
    out = []
    for folder in (*PRODUCT, "bench", "proto"):
        for suffix in suffixes:
            out += [p for p in (REPO / folder).rglob(f"*{suffix}") if "_pb2" not in p.name]
    return sorted(out)


def _python() -> list[Path]:
    return [p for p in _sources(".py") if p.relative_to(REPO).parts[0] in PRODUCT]


def test_no_comment_cites_a_numbered_contract() -> None:
    pattern = re.compile(r"\bcontracts?[ -]?\d+", re.IGNORECASE)
    found = [
        f"{p.relative_to(REPO)}:{i}: {line.strip()}"
        for p in _sources(".py", ".proto", ".sh", ".js")
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if pattern.search(line)
    ]
    assert not found, "cite a docs/architecture.md section instead:\n" + "\n".join(found)


def test_cited_architecture_sections_exist() -> None:
    sections = set(re.findall(r"^#+ (.+?)\s*$", ARCHITECTURE.read_text(), re.MULTILINE))
    # a citation may wrap onto the next comment line: docs/architecture.md\n# "Import rules"
    cite = re.compile(r'architecture\.md[\s#*"]*?\s"([^"]+)"')
    cited: dict[str, list[str]] = {}
    for p in [*_sources(".py", ".proto", ".sh"), *(REPO / "tests").rglob("*.py")]:
        for name in cite.findall(p.read_text()):
            cited.setdefault(" ".join(name.split()), []).append(str(p.relative_to(REPO)))
    assert cited, "no citations found: wrong pattern?"
    missing = {name: where for name, where in cited.items() if name not in sections}
    assert not missing, f"sections not in docs/architecture.md: {missing}"


def _docstrings(tree: ast.AST) -> set[int]:
    kinds = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)
    return {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, kinds)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }


def _assigned_name(tree: ast.AST, node: ast.AST) -> str:
    for parent in ast.walk(tree):
        if isinstance(parent, ast.Assign | ast.AnnAssign) and parent.value is node:
            targets = parent.targets if isinstance(parent, ast.Assign) else [parent.target]
            return ",".join(t.id for t in targets if isinstance(t, ast.Name))
    return ""


def hand_kept_name_lists(source: str, rel: str) -> list[str]:
    """Literals in ``source`` (the file ``rel``) that spell out three or more wire names of
    one kind."""
    groups = {"estimators": ESTIMATORS, "strategies": STRATEGIES, "noise modes": NOISE_MODES}
    tree = ast.parse(source)
    docstrings = _docstrings(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            words = {e.value for e in node.elts if isinstance(e, ast.Constant)}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) in docstrings:
                continue  # prose that describes each name is not a list to keep in step
            words = set(re.findall(r"[a-z][a-z0-9_]*", node.value))
        else:
            continue
        for kind, names in groups.items():
            hit = words & set(names)
            if len(hit) >= 3 and (rel, _assigned_name(tree, node)) not in ORDERINGS:
                out.append(f"{rel}:{node.lineno}: {kind} {sorted(hit)}")
    return out


def test_wire_names_are_listed_in_uqvla_names_only() -> None:
    found = [
        row
        for p in _python()
        if p.relative_to(REPO).as_posix() != "service/uqvla/names.py"
        for row in hand_kept_name_lists(p.read_text(), p.relative_to(REPO).as_posix())
    ]
    assert not found, "import the list from uqvla.names (or derive it):\n" + "\n".join(found)


def test_the_checker_sees_a_hand_kept_list() -> None:
    source = 'MODES = ("two_way", "one_way", "shared")\nHELP = "save, random or amf"\n'
    rows = hand_kept_name_lists(source, "probe.py")
    assert rows == [
        "probe.py:1: noise modes ['one_way', 'shared', 'two_way']",
        "probe.py:2: strategies ['amf', 'random', 'save']",
    ]
    ordered = "REPORT_ESTIMATORS = ('vfd', 'gu', 'ace')\n"
    assert hand_kept_name_lists(ordered, "service/uqvla/controller/config.py") == []


def test_the_round_manifest_format_is_spelled_once() -> None:
    spelled = [
        str(p.relative_to(REPO))
        for p in _python()
        for _ in range(p.read_text().count(MANIFEST_FORMAT))
    ]
    assert spelled == ["service/uqvla/round_manifest.py"], spelled
