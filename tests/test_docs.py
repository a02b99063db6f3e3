"""The documentation holds together: links resolve, quoted commands parse, the keys are current.

Fast (no SUMO run): README.md and docs/*.md are read as text.

- Every relative link and image (``[text](path)``, ``[text](path#anchor)``, ``(#anchor)``)
  points to a file or folder of the repository, and an anchor to a heading of the target
  page, by GitHub's rule for a heading's id.
- Every ``ocbf-traffic ...`` command line quoted in a ``sh`` block (or one without a
  language) or in inline code parses
  with the package's own parser (``ocbf_traffic.cli.build_parser``, the parser ``main`` builds),
  without running anything. Placeholders stand for values: ``$VAR`` and ``${...}`` for
  anything, ``<scenario>`` or an upper-case name (``RUN_A``, ``S``) for what the option takes
  (its first choice, or 1 where it takes a number), ``[--opt X]`` for an option one may give,
  ``...`` for more options, ``A..B`` for a value from A to B (the runs behind a figure).
- The table between ``<!-- keys:begin -->`` and ``<!-- keys:end -->`` in
  docs/configuration.md is ``keys_markdown()``, what ``ocbf-traffic keys`` prints
  (``ocbf-traffic keys --write docs/configuration.md`` makes it so).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
import unicodedata
from pathlib import Path

import pytest

from tests.conftest import ROOT

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

FENCE = re.compile(r"^(```|~~~)(.*)$")
LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1", re.S)
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")


def split_fences(text: str) -> tuple[str, list[tuple[str, str]]]:
    """The page's prose (fenced blocks blanked, lines kept) and its fenced blocks
    ``(info string, body)``; a block left open runs to the end of the page, as on GitHub
    (its info string then starts with ``UNCLOSED``)."""
    prose, blocks, body, info, fence = [], [], [], None, None
    for line in text.split("\n"):
        m = FENCE.match(line.strip())
        if fence is None and m:
            fence, info, body = m.group(1), m.group(2).strip(), []
            prose.append("")
        elif fence is not None and line.strip() == fence:  # a closing fence has no info
            blocks.append((info, "\n".join(body)))
            fence = None
            prose.append("")
        elif fence is not None:
            body.append(line)
            prose.append("")
        else:
            prose.append(line)
    if fence is not None:
        blocks.append((f"UNCLOSED {info}", "\n".join(body)))
    return "\n".join(prose), blocks


def without_code(prose: str) -> str:
    """The prose without its inline code spans (a link inside code is no link)."""
    return INLINE_CODE.sub(lambda m: " " * len(m.group(0)), prose)


def slug(heading: str) -> str:
    """GitHub's id of a heading: its text (inline markup dropped, a link's text kept),
    lower case, every character but letters, digits, ``_``, ``-`` and spaces removed,
    spaces made hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"<[^>]+>", "", text)
    text = text.replace("`", "").replace("*", "")
    out = []
    for ch in text.lower():
        cat = unicodedata.category(ch)
        if ch in "-_ " or cat[0] in "LN" or cat == "Mn":
            out.append("-" if ch == " " else ch)
    return "".join(out)


def anchors(page: Path) -> set[str]:
    """The ids of the page's headings (a repeated one gets ``-1``, ``-2``, ... as on GitHub)."""
    prose, _ = split_fences(page.read_text())
    seen: dict[str, int] = {}
    out = set()
    for line in prose.split("\n"):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(page: Path) -> list[str]:
    prose, _ = split_fences(page.read_text())
    return LINK.findall(without_code(prose))


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The relative links of ``page`` whose file, folder or heading does not exist, or that
    leave ``root`` (the repository: a host shows nothing outside it)."""
    bad = []
    for target in links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page.resolve()
        if not dest.exists():
            bad.append(f"{page.name}: {target} (no {dest})")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{page.name}: {target} (no heading #{anchor} in {dest.name})")
        elif root.resolve() not in (dest, *dest.parents):
            bad.append(f"{page.name}: {target} (outside the repository)")
    return bad


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_code_block_is_closed(page: Path) -> None:
    """A fence opened inside a block (```sh twice) leaves the rest of the page code."""
    _, blocks = split_fences(page.read_text())
    assert [info for info, _ in blocks if info.startswith("UNCLOSED")] == []


# -- command lines --------------------------------------------------------------------------
SEPARATORS = {";", "&&", "||", "|", "&", "do", "then", "else", "done", "fi", "(", ")"}
PLACEHOLDER = re.compile(r"^<[^>]+>$|^[A-Z][A-Z0-9_]*(\.[A-Za-z0-9]+)?$")


def shell_commands(block: str) -> list[list[str]]:
    """The ``ocbf-traffic`` command lines of a shell block, as words: continuations joined,
    comments dropped, quoted strings over several lines kept whole, ``;``, ``&&``, ``|``,
    ``do`` ... split, ``VAR=value`` prefixes and whatever precedes ``ocbf-traffic``
    dropped."""
    out: list[list[str]] = []
    pending = ""
    for line in block.replace("\\\n", " ").split("\n"):
        pending = f"{pending}\n{line}" if pending else line
        try:
            words = shlex.split(pending, comments=True)
        except ValueError:  # a quote still open: the string goes on on the next line
            continue
        pending = ""
        out += commands_in(words)
    return out


def commands_in(words: list[str]) -> list[list[str]]:
    """Split words at shell separators; keep the pieces that run ``ocbf-traffic``."""
    pieces: list[list[str]] = [[]]
    for w in words:
        while w.endswith(";") and w != ";":
            pieces[-1].append(w[:-1])
            w = ";"
        if w in SEPARATORS:
            pieces.append([])
        else:
            pieces[-1].append(w)
    return [p[p.index("ocbf-traffic"):] for p in pieces if "ocbf-traffic" in p]


def inline_commands(prose: str) -> list[list[str]]:
    """The inline code spans that are an ``ocbf-traffic`` command line (a span naming a
    command alone, ``ocbf-traffic run``, names it: it is checked to exist, not parsed)."""
    out = []
    for m in INLINE_CODE.finditer(prose):
        code = " ".join(m.group(2).split())
        if "ocbf-traffic" not in code.split():
            continue
        try:
            words = shlex.split(code)
        except ValueError:
            words = code.split()
        out += commands_in(words)
    return out


def quoted_commands() -> list[tuple[str, list[str]]]:
    found = []
    for page in PAGES:
        prose, blocks = split_fences(page.read_text())
        for info, body in blocks:
            if info.split()[:1] in ([], ["sh"], ["bash"], ["shell"], ["console"]):
                found += [(page.name, c) for c in shell_commands(body)]
        found += [(page.name, c) for c in inline_commands(prose)]
    return found


def _subparser(command: str) -> argparse.ArgumentParser:
    from ocbf_traffic.cli import build_parser

    parser = build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command]


def _value_for(action: argparse.Action | None, word: str) -> str:
    """What a placeholder stands for, as the option (or positional) ``action`` takes it."""
    if action is not None and action.choices:
        return str(next(iter(action.choices)))
    if action is not None and action.type in (int, float):
        return "1"
    return re.sub(r"[<>]", "", word) or "x"


def concrete(argv: list[str]) -> list[str]:
    """``argv`` with its placeholders made values the parser can take."""
    from ocbf_traffic.cli import _command_of

    words = []
    for w in argv:
        if re.fullmatch(r"\$\{[^}]*\}|\$\w+", w):
            w = "<var>"  # a shell variable as a word: a placeholder
        w = re.sub(r"\$\{[^}]*\}|\$\w+", "1", w)  # inside a word: some text
        w = re.sub(r"^(-?\d+(?:\.\d+)?)\.\.-?\d+(?:\.\d+)?$", r"\1", w)  # 55..65: one of them
        w = w.strip("[]")                          # [--opt X]: an option one may give
        if w and w not in ("...", "…"):
            words.append(w)
    command = _command_of(words)
    if command is None:
        return words
    sub = _subparser(command)
    options = {s: a for a in sub._actions for s in a.option_strings}
    positionals = [a for a in sub._actions if not a.option_strings]
    out, previous, npos = [], None, 0
    for w in words:
        if w.startswith("-"):
            previous = options.get(w.split("=", 1)[0])
            out.append(w)
            continue
        takes = previous is not None and previous.nargs != 0 and not isinstance(
            previous, argparse._StoreTrueAction | argparse._StoreFalseAction)
        action = previous if takes else None
        if action is None and w != command and npos < len(positionals):
            action = positionals[npos]
        if w != command and not takes:
            npos += 1
        previous = None
        out.append(_value_for(action, w) if PLACEHOLDER.match(w) or "<" in w else w)
    return out


def parse_error(argv: list[str]) -> str | None:
    """None if ``ocbf-traffic argv`` parses (nothing is run), else argparse's message."""
    from ocbf_traffic.cli import COMMANDS, _command_of, build_parser

    words = concrete(argv[1:])
    command = _command_of(words)
    if command is None and words and not words[0].startswith("-"):
        return f"no such command: {words[0]}"
    if len(words) == 1 and command in {name for name, _, _ in COMMANDS}:
        return None  # the command named, as in `ocbf-traffic run`
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser(command).parse_args(words)
    except SystemExit as exc:
        if exc.code not in (0, None):  # --help and --version exit 0
            return err.getvalue().strip().splitlines()[-1]
    return None


def test_the_docs_quote_commands():
    """The check below sees the commands (a regex gone wrong would check nothing)."""
    found = quoted_commands()
    assert len(found) > 80
    pages = {p for p, _ in found}
    assert {"README.md", "getting-started.md", "results.md"} <= pages


def test_every_quoted_command_line_parses():
    bad = [f"{page}: {' '.join(argv)}: {msg}" for page, argv in quoted_commands()
           if (msg := parse_error(argv)) is not None]
    assert bad == []


def test_a_broken_link_and_a_bad_option_are_caught(tmp_path: Path):
    """The checks can fail: a page with a missing file, a missing heading and a good link;
    a command with an option no command has, one with a bad choice, and good ones."""
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("# A heading: with `code`, punctuation!\n\n# Twice\n"
                                       "# Twice\n")
    page.write_text("[a](missing.md) [b](there.md#nope)"
                    " [c](there.md#a-heading-with-code-punctuation)"
                    " [d](there.md#twice-1) [e](#gone) [f](../out.md)"
                    " `[not a link](nowhere.md)`\n```sh\n[x](in-code.md)\n```\n")
    (tmp_path.parent / "out.md").touch()
    bad = broken_links(page, root=tmp_path)
    assert [b.split(" ")[1] for b in bad] == ["missing.md", "there.md#nope", "#gone", "../out.md"]
    assert parse_error(["ocbf-traffic", "run", "merging", "--no-such-option"]) is not None
    assert parse_error(["ocbf-traffic", "run", "merging", "--controller", "krauss"]) is not None
    assert parse_error(["ocbf-traffic", "frobnicate"]) is not None
    assert parse_error(["ocbf-traffic", "run", "merging", "--controller", "<arm>"]) is None
    assert parse_error(["ocbf-traffic", "animate", "RUN", "[--fps", "N]", "--out", "x.gif"]) is None
    assert shell_commands("for c in a b; do ocbf-traffic run $n --seed 1 \\\n  --out x; done"
                          "  # a comment\n") == [["ocbf-traffic", "run", "$n", "--seed", "1",
                                                   "--out", "x"]]
    assert split_fences("```sh\n```sh\nocbf-traffic run x\n```\n```\n")[1][-1][0] == "UNCLOSED "
    assert slug("5. When a pair's order is revised") == "5-when-a-pairs-order-is-revised"
    assert slug("Crossing order `fifo_cp`") == "crossing-order-fifo_cp"


# -- the keys table -------------------------------------------------------------------------
def test_the_configuration_page_holds_the_current_keys():
    from ocbf_traffic.cli import KEYS_BEGIN, KEYS_END
    from ocbf_traffic.scenario.config import keys_markdown

    text = (ROOT / "docs" / "configuration.md").read_text()
    assert text.count(KEYS_BEGIN) == text.count(KEYS_END) == 1
    block = text.split(KEYS_BEGIN, 1)[1].split(KEYS_END, 1)[0]
    assert block.strip("\n") + "\n" == keys_markdown(), (
        "docs/configuration.md is stale: run `ocbf-traffic keys --write docs/configuration.md`")
