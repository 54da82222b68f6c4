#!/usr/bin/env python3
"""Every repository path that README.md, docs/*.md and tools/*/README.md
name must exist.

A path is looked for in inline code (`...`), fenced code blocks and markdown
link targets ([text](target)). Inside code, each word (split at spaces and
`=`) is a candidate once stripped of quotes, brackets and trailing
punctuation, and of a `#anchor` or a `:LINE` suffix. A candidate is a
repository path when it is made of path characters only (letters, digits,
`_ . - /`) and either contains a `/` or ends in one of EXTENSIONS.
Not checked, by rule:

  - URLs, and `host:port` / `serial:DEV:BAUD` link URLs: anything with a
    `:` left once the `:LINE` suffix is gone;
  - inline code that is the text of a link to a URL ([`x.py`](https://...)):
    it names the URL's file;
  - absolute paths (/etc/..., /dev/..., /var/lib/...) and ~/...: the target
    machine's, not the repository's;
  - paths that leave the repository (../shared/peers, beside the checkout);
  - placeholders: a word with `<`, `>`, `*`, `$`, `{`, `}` or `...`, or with
    an all-capitals segment (DIR/summary.json, FILE);
  - generated output: under GENERATED_DIRS (irl-out/, target/), and bare
    names with an OUTPUT_EXTENSIONS ending (summary.json, mass.png,
    px4-f8.json: what a run writes; no such file is in the repository);
  - a bare name in a command, i.e. among other words in a code span or in a
    fenced block (`check-config bad.yaml`: commands take the user's files;
    with a folder, `check-config config/px4.yaml`, it is checked);
  - a word with a `/` and no extension whose first segment is no folder of
    the repository or of a crate's source (m/s, p50/p99, dv_up/dt,
    answers/timeouts: units, ratios and prose, not paths).

A link target must exist relative to the doc's own folder (as GitHub
resolves it). A path in code must exist relative to the repository root
(a `../` path that leaves the repository from there, `../shared/peers`, is
not checked), the doc's own folder, or, for a module path of a crate
(`pilot/mod.rs`, `irl/`), one of SOURCE_ROOTS. A bare name (`conformance.rs`,
`irl/`) must be the name of some file or folder in the repository. A link
to `FILE.md#anchor` or `#anchor` must also find the anchor among the
headings of that file (GitHub's slugs).

Usage: doc_paths.py [--self-test] [REPO_ROOT]
Prints `file:line: path` for each missing path and exits 1 if there is one.
"""
import os
import re
import sys

EXTENSIONS = (
    ".rs", ".md", ".yaml", ".yml", ".py", ".toml", ".service", ".rules",
    ".json", ".jsonl", ".sh", ".lock", ".txt", ".png", ".svg", ".csv",
)
SOURCE_ROOTS = ("src", "core/src", "sitl/src")
GENERATED_DIRS = ("irl-out/", "target/")
OUTPUT_EXTENSIONS = (".json", ".jsonl", ".png", ".svg", ".csv")
SKIP_DIRS = {".git", "target", "irl-out", "__pycache__"}

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE = re.compile(r"(`+)(.+?)\1")
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
PATHY = re.compile(r"^[A-Za-z0-9_.][A-Za-z0-9_./-]*$")
STRIP = "\"'`()[]{},;!?"
LINE_SUFFIX = re.compile(r":\d+(-\d+)?$")
CAPS_SEGMENT = re.compile(r"^[A-Z][A-Z0-9_]*$")


def doc_files(root):
    """README.md, docs/*.md and the READMEs of the tool folders."""
    out = [os.path.join(root, "README.md")]
    d = os.path.join(root, "docs")
    if os.path.isdir(d):
        out += [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.endswith(".md")]
    tools = os.path.join(root, "tools")
    if os.path.isdir(tools):
        out += [os.path.join(tools, t, "README.md") for t in sorted(os.listdir(tools))]
    return [p for p in out if os.path.isfile(p)]


def basenames(root):
    names = set()
    for r, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS]
        names.update(files)
        names.update(d + "/" for d in dirs)
    return names


def slug(heading):
    """GitHub's anchor for a heading."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(path, cache={}):
    if path not in cache:
        found, seen, fenced = set(), {}, False
        with open(path, encoding="utf-8") as f:
            for line in f:
                if FENCE.match(line):
                    fenced = not fenced
                m = None if fenced else re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
                if m:
                    s = slug(m.group(1).replace("`", ""))
                    n = seen.get(s, 0)
                    seen[s] = n + 1
                    found.add(s if n == 0 else f"{s}-{n}")
        cache[path] = found
    return cache[path]


URL_LINK = re.compile(r"\[([^\]]*)\]\(\s*<?[a-z]+:[^)]*\)")


def candidates(line, fenced):
    """(word, is_link, in_command) of one line that may name a path;
    in_command: the word is one of several in a code span or block."""
    if fenced:
        spans = [line]
    else:
        for m in LINK.finditer(INLINE.sub("", line)):
            yield m.group(1), True, False
        spans = [m.group(2) for m in INLINE.finditer(URL_LINK.sub("", line))]
    for span in spans:
        words = [w for w in re.split(r"[\s=]+", span) if w]
        for word in words:
            yield word, False, fenced or len(words) > 1


def clean(word, root):
    """(path, anchor) a word names, or None when the rules above skip it."""
    w = word.strip(STRIP).rstrip(".:")
    if not w or "://" in w or w.startswith(("mailto:", "#")):
        return None
    path, _, anchor = w.partition("#")
    path = LINE_SUFFIX.sub("", path)
    if path.startswith("./"):
        path = path[2:]
    if ":" in path or path.startswith(("/", "~")) or "..." in path:
        return None
    if any(c in path for c in "<>*${}") or not PATHY.match(path):
        return None
    has_ext = path.endswith(EXTENSIONS)
    if not ("/" in path or has_ext):
        return None
    segments = [s for s in path.split("/") if s not in ("", ".", "..")]
    if not segments or any(CAPS_SEGMENT.match(s) for s in segments):
        return None
    if path.startswith(GENERATED_DIRS) or path.rstrip("/") + "/" in GENERATED_DIRS:
        return None
    if "/" not in path and path.endswith(OUTPUT_EXTENSIONS):
        return None
    if not has_ext and "/" in path.rstrip("/") and not path.startswith(".."):
        first = segments[0]
        if not any(os.path.isdir(os.path.join(root, b, first)) for b in ("",) + SOURCE_ROOTS):
            return None
    return path, anchor


def resolve(root, doc_dir, path, names, is_link):
    """The file or folder the path names, '' when it leaves the repository
    (not checked), None when it is missing. A link target is relative to
    the doc's folder only, as GitHub resolves it; a path in code is tried
    from the root, the doc's folder and the crates' source roots."""
    if is_link:
        bases = [doc_dir]
    else:
        bases = [root, doc_dir] + [os.path.join(root, s) for s in SOURCE_ROOTS]
    for b in bases:
        p = os.path.normpath(os.path.join(b, path))
        if not (p + os.sep).startswith(root + os.sep):
            return ""
        if os.path.exists(p) and (not path.endswith("/") or os.path.isdir(p)):
            return p
    if not is_link and "/" not in path.rstrip("/") and path in names:
        return "bare"
    return None


def check(root):
    root = os.path.abspath(root)
    names = basenames(root)
    missing = []
    check.checked = 0
    for doc in doc_files(root):
        doc_dir = os.path.dirname(doc)
        rel_doc = os.path.relpath(doc, root)
        fenced = False
        with open(doc, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                if FENCE.match(line):
                    fenced = not fenced
                    continue
                for word, is_link, in_command in candidates(line, fenced):
                    c = clean(word, root)
                    if c is None or (in_command and "/" not in c[0]):
                        continue
                    path, anchor = c
                    check.checked += 1
                    found = resolve(root, doc_dir, path, names, is_link)
                    if found is None:
                        missing.append(f"{rel_doc}:{n}: {path}")
                    elif (
                        anchor
                        and found not in ("", "bare")
                        and found.endswith(".md")
                        and os.path.isfile(found)
                        and anchor not in anchors(found)
                    ):
                        missing.append(f"{rel_doc}:{n}: {path}#{anchor}")
                if not fenced:
                    for a in re.findall(r"\]\(#([^)\s]+)\)", line):
                        if a not in anchors(doc):
                            missing.append(f"{rel_doc}:{n}: #{a}")
    return missing


SELF_TEST_DOC = """# Sample

## Link loss: standby and re-engaging

Checked: `src/lib.rs`, `core/src/lqr.rs:105`, [x](docs/daemon.md),
[y](docs/daemon.md#link-loss-standby-and-re-engaging), `pilot/mod.rs`,
`irl/`, `conformance.rs`, `cargo run -- check-config config/px4.yaml`,
[z](#link-loss-standby-and-re-engaging), `./config/px4.yaml`.
Missing: `src/lqr.rs`, `tools/gone.py`, [w](docs/nothing.md),
[v](docs/daemon.md#no-such-section), `nowhere.rs`, [u](#no-such-anchor).
Skipped: `../shared/peers`, `/etc/irl-pilot/config.yaml`, `DIR/summary.json`,
`irl-out/flight.jsonl`, `./irl-out`, `summary.json`, `udpin:0.0.0.0:14540`,
`https://mavlink.io/x.md`, `m/s`, `p50/p99`, `<dir>/x.rs`, `*.png`,
`serial:/dev/ttyAMA0:921600`, `irl_core::config::limits`, `answers/timeouts`,
`target/release/irl-pilot`, [`telemetry.py`](https://github.com/o/r/telemetry.py),
`irl-pilot check-config my.yaml`.

```sh
$ irl-pilot check-config bad.yaml
cargo run --release -- demo --scenario sitl/scenarios/payload.yaml
cargo run --release -- demo --scenario sitl/scenarios/gone.yaml
```
"""

SELF_TEST_SUBDOC = """In docs/: [r](../README.md), [d](daemon.md), `docs/daemon.md`,
[g](../tools/gone.md), `../shared/peers`, [o](../../outside.md),
[l](docs/daemon.md).
"""

SELF_TEST_MISSING = [
    "README.md:9: docs/nothing.md",
    "README.md:9: src/lqr.rs",
    "README.md:9: tools/gone.py",
    "README.md:10: docs/daemon.md#no-such-section",
    "README.md:10: nowhere.rs",
    "README.md:10: #no-such-anchor",
    "README.md:21: sitl/scenarios/gone.yaml",
    "docs/sub.md:2: ../tools/gone.md",
    "docs/sub.md:3: docs/daemon.md",
]


def self_test(root):
    """Runs the check on SELF_TEST_DOC as the README of a copy of the
    repository's docs and sources (names only), and compares."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for rel in ("src/lib.rs", "src/pilot/mod.rs", "core/src/lqr.rs",
                    "core/src/irl/mod.rs", "sitl/tests/conformance.rs",
                    "sitl/scenarios/payload.yaml", "config/px4.yaml"):
            os.makedirs(os.path.join(tmp, os.path.dirname(rel)), exist_ok=True)
            open(os.path.join(tmp, rel), "w").close()
        os.makedirs(os.path.join(tmp, "docs"))
        shutil.copy(os.path.join(root, "docs", "daemon.md"), os.path.join(tmp, "docs"))
        with open(os.path.join(tmp, "README.md"), "w") as f:
            f.write(SELF_TEST_DOC)
        with open(os.path.join(tmp, "docs", "sub.md"), "w") as f:
            f.write(SELF_TEST_SUBDOC)
        got = [m for m in check(tmp) if not m.startswith("docs/daemon.md")]
    if got != SELF_TEST_MISSING:
        print("self-test FAILED\nexpected:", *SELF_TEST_MISSING, "got:", *got, sep="\n  ")
        return 1
    print(f"self-test ok ({len(got)} missing paths found, the skipped ones skipped)")
    return 0


def main(argv):
    args = [a for a in argv if a != "--self-test"]
    root = args[0] if args else os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    if "--self-test" in argv:
        return self_test(root)
    missing = check(root)
    for m in missing:
        print(m)
    if missing:
        print(f"{len(missing)} path(s) named in README.md, docs/ and tools/*/README.md do not exist", file=sys.stderr)
        return 1
    print(f"doc_paths: {check.checked} path mentions in README.md, docs/ and tools/*/README.md, all present")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
