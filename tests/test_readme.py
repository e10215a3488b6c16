"""What the README (and the pages its first screen sends a newcomer to) names exists: every `semloc`
command of its code blocks composes as the CLI would run it (an unknown key, group option or command
fails), every repository path it names is in the repository, every `group=option` of its text is an
option of that group and every `a.b.c=` key a key of some command's config."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from semloc import api, cli

ROOT = Path(__file__).resolve().parents[1]
DOCS = ["README.md", "docs/dataset.md", "docs/usage.md"]
GROUPS = ("pipeline", "features", "matcher", "retrieval", "segmentation", "map", "solver", "scorer", "executor")
#: top folders of the repository: a backticked path starting with one of them must exist
REPO_DIRS = ("docs/", "conf/", "benchmarks/", "tests/", "semloc/", "core/", "plugins/", ".ci/")


def _blocks(name: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", (ROOT / name).read_text(), re.S)


def _command_lines(name: str) -> list[str]:
    """Each shell line of the file's bash blocks, its comment removed."""
    out = []
    for block in _blocks(name):
        for line in block.splitlines():
            line = re.sub(r"\s+#\s.*$", "", line).strip()
            if line and not line.startswith("#"):
                out.append(line)
    return out


def _semloc_calls(name: str) -> list[list[str]]:
    calls = []
    for line in _command_lines(name):
        for part in re.split(r"\s*&&\s*", line):
            words = shlex.split(part)
            if words and words[0] in ("semloc", ".venv/bin/semloc"):
                calls.append([w for w in words[1:] if w != "..."])      # `...`: the rest of the command above
    return calls


CALLS = [(name, call) for name in DOCS for call in _semloc_calls(name)]


def test_the_docs_have_commands_to_check():
    """The parser finds the README's commands (a test that reads nothing would pass on anything)."""
    readme = [c for n, c in CALLS if n == "README.md"]
    assert ["demo"] in readme
    assert any(c[:2] == ["import", "colmap"] for c in readme) and any(c[0] == "build-map" for c in readme)
    assert len(CALLS) >= 25, len(CALLS)


@pytest.mark.parametrize("name,call", CALLS, ids=[f"{n}:{' '.join(c)[:60]}" for n, c in CALLS])
def test_each_command_composes_as_written(name, call, tmp_path, monkeypatch, capsys):
    """`semloc CMD ARGS --cfg` composes CMD's config with ARGS exactly as the command would run, without
    running it: an unknown command, option, group option or key exits 2 with the message."""
    monkeypatch.chdir(tmp_path)       # relative paths of the examples (mymap, results/) do not exist here
    rc = cli.main(call if call[0] == "plugins" else [*call, "--cfg"])
    err = capsys.readouterr().err
    assert rc == 0, f"{name}: semloc {' '.join(call)} -> {err.strip()}"


def test_a_wrong_key_in_a_command_is_caught(tmp_path, monkeypatch, capsys):
    """The check above fails on what a doc could get wrong."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["build-map", "dataset.path=d", "map_dir=m", "map.patchmatch.max_size=9", "--cfg"]) == 2
    assert cli.main(["localize", "features.r2d2.weight=x", "--cfg"]) == 2
    assert cli.main(["localize", "segmentation=espnet", "--cfg"]) == 2
    assert cli.main(["import", "colmap", "model=a", "images=b", "querys=c", "out=d", "--cfg"]) == 2
    assert cli.main(["build_map", "--cfg"]) == 2
    capsys.readouterr()


def _named_paths(text: str) -> set[str]:
    paths = set()
    for token in re.findall(r"`([^`\n]+)`", text) + [w for b in re.findall(r"```(?:bash|toml|python)?\n(.*?)```", text, re.S)
                                                    for w in b.split()]:
        for word in re.split(r"[\s,()\[\]=]+", token):
            word = word.rstrip(".:;'\"")
            if word.startswith(REPO_DIRS) or word in ("install.sh", ".ci/run"):
                paths.add(word)
    return paths


@pytest.mark.parametrize("name", DOCS)
def test_every_repository_path_named_exists(name):
    missing = []
    for path in sorted(_named_paths((ROOT / name).read_text())):
        if re.search(r"[A-Z]{3,}|<", path):          # a placeholder (RESULTS/..., <name>)
            continue
        if "{" in path:                              # semloc/models/synth_{day,night}.pt
            head, alts, tail = re.match(r"(.*)\{(.*)\}(.*)", path).groups()
            candidates = [head + a + tail for a in alts.split(",")]
        else:
            candidates = [path]
        for p in candidates:
            if not (list(ROOT.glob(p)) if "*" in p else (ROOT / p).exists()):
                missing.append(p)
    assert not missing, f"{name} names paths that are not in the repository: {missing}"


def _prose(text: str) -> str:
    return re.sub(r"```.*?```", "", text, flags=re.S)


def _option_tokens(text: str) -> list[tuple[str, str]]:
    out = []
    for token in re.findall(r"`([^`\n]+)`", _prose(text)):
        if "hydra.searchpath=" in token:           # a pipeline of the user's own folder (docs/dataset.md)
            continue
        for word in token.split():
            m = re.fullmatch(r"([a-z_]+)=(\[?[a-z0-9_,]+\]?)", word)
            if m and m.group(1) in GROUPS:
                out.append(m.groups())
    return out


@pytest.mark.parametrize("name", DOCS)
def test_every_group_option_named_exists(name):
    tokens = _option_tokens((ROOT / name).read_text())
    assert name != "README.md" or len(tokens) >= 10, tokens
    unknown = []
    for group, value in tokens:
        options = set(api.group_options(group)) | ({"auto"} if group in ("retrieval", "segmentation") else set())
        for v in value.strip("[]").split(","):
            if v and v not in options and not (group == "features" and v == "grid_patches"):   # the plugin example's
                unknown.append(f"{group}={v}")
    assert not unknown, f"{name} names options that do not exist: {unknown}"


def _walk(node, keys: set[str], prefix: str = "") -> set[str]:
    if not isinstance(node, dict):
        node = OmegaConf.to_container(node, resolve=False)      # (a `???` value is a key too)
    for k, v in node.items():
        keys.add(f"{prefix}{k}")
        if isinstance(v, dict):
            _walk(v, keys, f"{prefix}{k}.")
    return keys


def _has_key(key: str, base: set[str]) -> bool:
    """key is in some command's config, or in localize's once its component is chosen (features.r2d2.*
    with features=[r2d2], segmentation.weights with some segmentation option)."""
    if key in base:
        return True
    group, rest = key.split(".", 1)
    if group == "features":
        options = [f"features=[{rest.split('.')[0]}]"]
    elif group in GROUPS:
        options = [f"{group}={o}" for o in api.group_options(group) if "/" not in o]
    else:
        return False
    return any(key in _walk(api.compose("localize", [o]), set()) for o in options
               if group != "features" or rest.split(".")[0] in api.group_options("features"))


def test_every_dotted_key_named_exists():
    base: set[str] = set()
    for command in cli.COMMANDS:
        _walk(api.compose(command, []), base)
    assert _has_key("map.patchmatch.max_image_size", base) and _has_key("features.r2d2.weights", base)
    assert not _has_key("features.r2d2.weight", base) and not _has_key("map.patchmatch.max_size", base)
    named = set()
    for name in DOCS:
        for token in re.findall(r"`([^`\n]+)`", _prose((ROOT / name).read_text())):
            for word in token.split():
                m = re.fullmatch(r"\+{0,2}([a-z_]+(?:\.[a-zA-Z_0-9]+)+)=.*", word)
                if m and not re.search(r"\.[A-Z]", m.group(1)):      # features.LABEL.option: a placeholder
                    named.add((name, m.group(1)))
    assert len(named) >= 8, named
    unknown = sorted(f"{n}: {k}" for n, k in named
                     if not k.startswith(("sfm.mapper.", "hydra.")) and not _has_key(k, base))   # (+sfm.mapper.*: new keys)
    assert not unknown, f"keys the docs name that no config has: {unknown}"
