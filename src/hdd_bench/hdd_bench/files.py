"""Where the bench's files are and how it reads YAML (no other bench module needed)."""
from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from hdd_common.params import ConfigError


def config_dir() -> Path:
    """The repository's ``config`` folder (``HDD_BENCH_CONFIG`` overrides)."""
    env = os.environ.get("HDD_BENCH_CONFIG")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "config" / "drives").is_dir():
            return parent / "config"
    return Path.cwd() / "config"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``5e-05`` as a number (YAML 1.2), as people write it."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(path: Path) -> dict:
    """YAML mapping from ``path``; syntax errors and non-mappings become ConfigError."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{path}:{where}: YAML syntax error: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data
