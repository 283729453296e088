"""Where the bench's files are and how it reads YAML (no other bench module needed)."""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from hdd_common.params import ConfigError

CONFIG_ENV = "HDD_BENCH_CONFIG"


@dataclass(frozen=True)
class ConfigLocation:
    """The config folder found (``path``), the way it was found, and every place looked at."""
    path: Path
    found_by: str
    looked_at: tuple[str, ...]


def config_dir() -> Path:
    """The bench's ``config`` folder (drives/, params/, campaigns/, controller_sets.yaml).

    The first of these that exists wins:

    1. ``$HDD_BENCH_CONFIG``: the user's own folder (set but not a folder is an error, so a typo
       never silently falls back to the shipped files);
    2. the checkout this code runs from, ``<checkout>/config``, when this module is
       ``<checkout>/src/hdd_bench/hdd_bench/files.py`` (pip editable install, colcon
       ``--symlink-install``, PYTHONPATH into src/);
    3. the installed package's ``share/hdd_bench/config``, found with ament_index_python in
       AMENT_PREFIX_PATH (a colcon install's ``setup.sh`` sets it).

    None of them: ConfigError naming every place looked at and the fix.
    """
    return locate_config().path


def locate_config(module_file: Path | None = None) -> ConfigLocation:
    """:func:`config_dir` with how it was found (``module_file``: this module, or a stand-in in tests)."""
    env = os.environ.get(CONFIG_ENV)
    if env:
        if not Path(env).is_dir():
            raise ConfigError(f"{CONFIG_ENV}={env}: no such folder; point it at a folder holding drives/, "
                              f"params/, campaigns/ and controller_sets.yaml, or unset it")
        return ConfigLocation(Path(env), CONFIG_ENV, (f"{CONFIG_ENV}={env}",))
    looked = [f"{CONFIG_ENV} (not set)"]
    checkout = _checkout_config(Path(module_file or __file__).resolve())
    looked.append(f"the checkout: {_seen(checkout)}" if checkout else
                  "the checkout: this code does not run from one (not <checkout>/src/hdd_bench/...)")
    if checkout and checkout.is_dir():
        return ConfigLocation(checkout, "checkout", tuple(looked))
    share, why = _share_config()
    looked.append(f"the installed share folder: {_seen(share) if share else why}")
    if share and share.is_dir():
        return ConfigLocation(share, "share", tuple(looked))
    raise ConfigError("no config folder found; looked at " + "; ".join(looked) + ". Fix: set "
                      f"{CONFIG_ENV} to a config folder, run from a checkout, or source the colcon "
                      "install's setup.sh (which sets AMENT_PREFIX_PATH) after `colcon build`")


def _seen(path: Path) -> str:
    return str(path) if path.is_dir() else f"{path} (missing)"


def _checkout_config(module_file: Path) -> Path | None:
    """``<checkout>/config`` if ``module_file`` is this module's place in a checkout, else None."""
    if len(module_file.parents) < 5:
        return None
    root = module_file.parents[4]      # files.py -> core/ -> hdd_bench/ -> src/hdd_bench/ -> src/ -> checkout
    if not (root / "src" / "hdd_bench" / "setup.py").is_file():
        return None
    return root / "config"


def _share_config() -> tuple[Path | None, str]:
    """(``share/hdd_bench/config`` of the installed package, or None and why there is none)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None, "ament_index_python is not importable"
    try:
        # no warning of its own for a missing share folder: the caller reports it with the rest
        return Path(get_package_share_directory("hdd_bench", print_warning=False)) / "config", ""
    except PackageNotFoundError:
        return None, f"hdd_bench is in no ament prefix of AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')}"
    except (EnvironmentError, ValueError) as exc:     # AMENT_PREFIX_PATH unset or empty
        return None, f"no ament index ({exc})"


class YamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``5e-05`` as a number (YAML 1.2), as people write it."""


YamlLoader.add_implicit_resolver(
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
        data = yaml.load(text, Loader=YamlLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{path}:{where}: YAML syntax error: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def campaign_file(arg: str) -> Path:
    """The campaign file an argument names: a path as given (an existing file, or anything with a
    folder or a .yaml suffix), else a bare name such as ``paper``: ``config_dir()/campaigns/<name>.yaml``,
    so an installed bench runs its shipped campaigns from any folder."""
    p = Path(arg)
    if p.exists() or len(p.parts) != 1 or p.suffix in (".yaml", ".yml"):
        return p
    folder = config_dir() / "campaigns"
    f = folder / f"{arg}.yaml"
    if not f.is_file():
        known = sorted(x.stem for x in folder.glob("*.yaml"))
        raise ConfigError(f"campaign {arg!r}: no such file here, nor {f}; give a campaign file's path or "
                          f"the name of one in {folder}: {', '.join(known) or '(none)'}")
    return f
