"""The README's and docs' examples against what the code prints, so a change that moves a figure
or a flag fails here instead of misleading a reader.

What is checked, all on a CPU in seconds, nothing downloaded:
- every `crobo ...` command line in README.md, docs/*.md and the modules' docstrings names a
  command that exists, options that its `--help` lists, and (`crobo pretrain`) `key=value`
  overrides that the config accepts;
- a fenced block marked `<!-- docs-test: plan -->` holds a `crobo pretrain ... --plan` command
  and a part of its JSON output: every `"key": value` shown must be what the command prints;
- the tables marked `commands` (docs/README.md), `presets` (README.md) and `micro-batch`
  (docs/pretrain.md) against `crobo --help` and the presets' resolved configs;
- every `random:` encoder spec in the docs builds, every `hf-hub:` spec is well formed, and every
  statement of the `random:` grammar (docs and `--help` texts) is the one `crobo.encoders` takes;
- the README's length and its first lines (the two set-up commands).
"""

from __future__ import annotations

import ast
import contextlib
import io
import json
import re
import shlex
from functools import cache
from pathlib import Path

import pytest

from crobo.cli import COMMANDS, main
from crobo.config import load_config, preset_names
from crobo.encoders import RANDOM_SPEC, random_vit

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
SOURCES = sorted((ROOT / "src" / "crobo").rglob("*.py"))
MARKER = re.compile(r"<!--\s*docs-test:\s*([\w-]+)\s*-->")
RANDOM_GRAMMAR = "random:<size>[-<blocks>][/<patch>@<side>][:<seed>]"


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def fenced_blocks(text: str) -> list[tuple[str | None, str, str, int]]:
    """(marker name or None, language, body, line number) of every ``` block; the marker is a
    `<!-- docs-test: NAME -->` comment on the line before the fence."""
    out, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        if lines[i].startswith("```"):
            lang, start = lines[i][3:].strip(), i
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            prev = lines[start - 1] if start else ""
            m = MARKER.search(prev)
            out.append((m[1] if m else None, lang, "\n".join(lines[start + 1 : j]), start + 1))
            i = j + 1
        else:
            i += 1
    return out


def marked_table(path: Path, name: str) -> list[list[str]]:
    """The rows (cells stripped, header first, separator dropped) of the table that follows the
    `<!-- docs-test: NAME -->` marker in `path`."""
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        m = MARKER.search(line)
        if m and m[1] == name:
            rows = []
            for row in lines[i + 1 :]:
                if not row.startswith("|"):
                    break
                cells = [c.strip() for c in row.strip().strip("|").split("|")]
                if not all(set(c) <= set("-: ") for c in cells):
                    rows.append(cells)
            assert rows, f"{rel(path)}: the table after '<!-- docs-test: {name} -->' is empty"
            return rows
    raise AssertionError(f"{rel(path)} has no '<!-- docs-test: {name} -->' table")


def run_crobo(*argv: str) -> tuple[int, str]:
    """`crobo ARGV` in this process: (exit code, stdout)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            code = main(list(argv))
        except SystemExit as stop:  # argparse's --help
            code = stop.code if isinstance(stop.code, int) else 1
    return code, buf.getvalue()


@cache
def help_text(verb: tuple[str, ...]) -> str:
    code, text = run_crobo(*verb, "--help")
    assert code == 0, f"crobo {' '.join(verb)} --help exited with {code}"
    return text


def verbs() -> list[tuple[str, ...]]:
    out = []
    for name, entry in COMMANDS.items():
        out += [(name, sub) for sub in entry] if isinstance(entry, dict) else [(name,)]
    return out


def doc_commands() -> list[tuple[str, str]]:
    """(where, command line) of every `crobo` command in the docs' shell blocks, their indented
    blocks and inline code, and in the modules' docstrings."""
    found = []

    top = "|".join(COMMANDS)

    def add(where: str, text: str, shell: bool = False) -> None:
        text = re.sub(r"\\\n\s*", " ", text)  # continuation lines
        for line in text.splitlines():
            line = re.sub(r"(^|\s)#.*", "", line).strip()  # a shell comment
            m = re.search(rf"(?:^|\s|/)crobo\s+(?=({top})\b)", line)
            if m:
                found.append((where, line[m.end() :]))
            elif shell and line.startswith("crobo "):  # a command name that does not exist
                found.append((where, line[len("crobo ") :]))

    for path in DOCS:
        text = path.read_text()
        for _, lang, body, line in fenced_blocks(text):
            if lang in ("", "bash", "sh", "console"):
                add(f"{rel(path)}:{line}", body, shell=True)
        no_fences = re.sub(r"```.*?```", "", text, flags=re.S)
        indented = "\n".join(ln for ln in no_fences.splitlines() if ln.startswith("    "))
        add(f"{rel(path)} (indented)", indented)
        for span in re.findall(r"`(crobo [^`]+)`", no_fences):
            add(f"{rel(path)} (inline)", span)
    for path in SOURCES:
        doc = ast.get_docstring(ast.parse(path.read_text()))
        if doc:
            add(
                f"{rel(path)} (docstring)",
                "\n".join(ln for ln in doc.splitlines() if ln[:1] == " "),
            )
    return found


def split_verb(tokens: list[str]) -> tuple[tuple[str, ...], list[str]] | None:
    """(the command's words, the rest), or None where the words are not a command (prose such as
    `crobo eval straightness|recon|probe` names several)."""
    table, words = COMMANDS, []
    while tokens and isinstance(table, dict) and tokens[0] in table:
        words.append(tokens[0])
        table = table[tokens[0]]
        tokens = tokens[1:]
    if isinstance(table, dict):
        return None
    return tuple(words), tokens


COMMAND_LINES = doc_commands()


def test_docs_name_commands():
    # the collection itself can fail: a parser that finds nothing checks nothing
    assert len(COMMAND_LINES) > 40
    assert any(where.startswith("README.md") for where, _ in COMMAND_LINES)


@pytest.mark.parametrize(
    ("where", "line"), COMMAND_LINES, ids=[f"{w} {c[:40]}" for w, c in COMMAND_LINES]
)
def test_command_line_matches_help(where: str, line: str):
    try:
        tokens = shlex.split(line)
    except ValueError:  # an unbalanced quote in prose
        tokens = line.split()
    tokens = [t for t in tokens if t not in ("...", "…")]
    split = split_verb(tokens)
    if split is None:
        assert "|" in line or not tokens, f"{where}: `crobo {line}` names no command"
        return
    verb, rest = split
    text = help_text(verb)
    for tok in rest:
        if tok.startswith("--"):
            flag = tok.split("=")[0]
            assert re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text), (
                f"{where}: `crobo {' '.join(verb)}` has no option {flag} (see its --help)"
            )
    if verb == ("pretrain",) and "--resume" not in rest:
        config = rest[rest.index("--config") + 1] if "--config" in rest else None
        overrides = [t for t in rest if "=" in t and not t.startswith("-")]
        load_config(config, overrides)  # raises ConfigError naming an unknown key


def flat_leaves(obj: dict, out: dict | None = None) -> dict:
    out = {} if out is None else out
    for key, value in obj.items():
        if isinstance(value, dict):
            flat_leaves(value, out)
        else:
            assert key not in out, f"--plan prints the key {key} twice; the test needs it once"
            out[key] = value
    return out


PLAN_BLOCKS = [
    (f"{rel(p)}:{line}", body)
    for p in DOCS
    for name, _, body, line in fenced_blocks(p.read_text())
    if name == "plan"
]


def test_plan_blocks_exist():
    assert any(where.startswith("README.md") for where, _ in PLAN_BLOCKS)


@pytest.mark.parametrize(("where", "body"), PLAN_BLOCKS, ids=[w for w, _ in PLAN_BLOCKS])
def test_plan_output_matches(where: str, body: str):
    command, *shown = body.splitlines()
    argv = shlex.split(command)
    assert argv[:2] == ["crobo", "pretrain"] and "--plan" in argv, f"{where}: not a --plan command"
    code, out = run_crobo(*argv[1:])
    assert code == 0, f"{where}: `{command}` exited with {code}"
    printed = flat_leaves(json.loads(out))
    doc = " ".join(line.lstrip("# ") for line in shown)
    pairs = re.findall(r'"(\w+)":\s*("[^"]*"|-?[\d.]+(?:e-?\d+)?|true|false|null)', doc)
    assert len(pairs) >= 5, f"{where}: too few figures shown to check"
    for key, value in pairs:
        assert key in printed, f"{where}: the doc shows {key}, which --plan does not print"
        assert json.loads(value) == printed[key], (
            f"{where}: the doc shows {key}: {value}, `{command}` prints {printed[key]!r}"
        )


def test_commands_table_matches_cli():
    rows = marked_table(ROOT / "docs" / "README.md", "commands")[1:]
    shown = {row[0].strip("`"): row[1] for row in rows}
    actual = {}
    for verb in verbs():
        entry = COMMANDS[verb[0]]
        entry = entry[verb[1]] if len(verb) > 1 else entry
        actual["crobo " + " ".join(verb)] = entry[1]
    assert shown == actual, "docs/README.md's command table differs from `crobo --help`"


def numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(r"\d+(?:\.\d+)?", cell)]


def test_presets_table_matches_configs():
    header, *rows = marked_table(README, "presets")
    col = {name: header.index(name) for name in header}
    seen: list[str] = []
    for row in rows:
        presets = re.findall(r"`(\w+)`", row[0])
        seen += presets
        visible_cell = row[col["visible target patches"]]
        visible, total = (numbers(part) for part in visible_cell.split(" of "))
        for i, name in enumerate(presets):
            cfg = load_config(name)
            # one figure for the row, or one per preset in the row's order ("6 / 14 of 64 / 144")
            want = tuple(xs[i] if len(xs) > 1 else xs[0] for xs in (visible, total))
            got = (cfg.model.num_visible, cfg.model.vit.num_patches)
            assert got == want, f"README presets table, {name}: {got} in its config"
            batch = numbers(row[col["clips (view pairs) a step"]])
            pairs = cfg.optim.global_batch * cfg.data.repeats
            assert batch == [cfg.optim.global_batch, pairs], f"README presets table, {name}"
            epochs = numbers(row[col["epochs (warm-up)"]])
            assert epochs == [cfg.optim.epochs, cfg.optim.warmup_epochs], (
                f"README presets table, {name}: epochs {cfg.optim.epochs} "
                f"({cfg.optim.warmup_epochs}) in its config"
            )
            context = row[col["source context"]]
            want = {"cls": "[CLS]", "none": "none", "patches": "all source tokens"}
            assert want[cfg.model.context] in context, f"README presets table, {name}: context"
    assert sorted(seen) == sorted(preset_names()), (
        "the README's presets table lists every preset once"
    )


def test_micro_batch_table_matches_presets():
    rows = marked_table(ROOT / "docs" / "pretrain.md", "micro-batch")[1:]
    for row in rows:
        m = re.search(r"`(\w+)`: (\d+) clips = (\d+) pairs", row[-1])
        assert m, f"docs/pretrain.md micro-batch table: cannot read '{row[-1]}'"
        cfg = load_config(m[1])
        assert (int(m[2]), int(m[3])) == (
            cfg.optim.micro_batch,
            cfg.optim.micro_batch * cfg.data.repeats,
        ), f"docs/pretrain.md: {m[1]}'s micro-batch is {cfg.optim.micro_batch} clips"


def doc_specs() -> set[str]:
    specs = set()
    for path in DOCS:
        specs |= set(
            re.findall(r"(?<![\w<])((?:random|hf-hub|local-dir):[^\s`\"',;)]+)", path.read_text())
        )
    # grammar placeholders (random:<size>..., hf-hub:ORG/NAME[@REVISION]) are not specs
    return {s for s in specs if not re.search(r"[<\[]|\.\.\.|:$", s)}


def test_encoder_specs_in_docs():
    specs = doc_specs()
    assert "random:tiny/8@64" in specs  # the collection can fail too
    for spec in specs:
        if spec.startswith("random:"):
            vit, _, info = random_vit(spec)  # raises CheckpointError on a spec it does not take
            m = RANDOM_SPEC.match(spec)
            assert vit.cfg.img_size == int(m["side"] or 224) and info["used"] == "random init"
        elif spec.startswith("hf-hub:"):
            assert re.fullmatch(r"hf-hub:[\w.-]+/[\w.-]+(@[\w.-]+)?", spec), spec
        else:
            assert spec.startswith("local-dir:") and len(spec) > len("local-dir:"), spec


def test_random_grammar_is_the_codes():
    assert RANDOM_GRAMMAR in random_vit.__doc__  # the one the code states
    texts = {rel(p): p.read_text() for p in DOCS}
    texts |= {f"crobo {' '.join(v)} --help": help_text(v) for v in verbs()}
    for where, text in texts.items():
        for stated in re.findall(r"random:<size>[^\s`),;]*", text):
            assert stated == RANDOM_GRAMMAR, (
                f"{where} states {stated}; the code takes {RANDOM_GRAMMAR}"
            )


def test_readme_is_one_screen():
    lines = README.read_text().splitlines()
    assert len(lines) <= 120, f"README.md has {len(lines)} lines; keep it to 120 (docs/ for more)"
    first = next(body for _, lang, body, _ in fenced_blocks(README.read_text()))
    assert [ln.split("#")[0].strip() for ln in first.splitlines()] == [
        "bash scripts/demo.sh",
        "bash scripts/test.sh",
    ]
