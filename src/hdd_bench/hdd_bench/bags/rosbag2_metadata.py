"""The emitter of a rosbag2 bag's metadata (``metadata.yaml`` and the MCAP's ``rosbag2`` metadata
record): the document rosbags' ``Writer.close`` builds
(:func:`hdd_bench.bags.rosbags_compat.bag_metadata`) as block YAML, by a small emitter of our own.

rosbags emits it with ruamel's ``YAML(typ='safe')``, twice per bag, most of the cost ruamel's
representer (in Python even over libyaml).  The document is a fixed tree of mappings, lists,
integers and strings, so it needs no general emitter: :func:`yaml_text` writes each string as a
double-quoted scalar (JSON's escapes are YAML's) and everything else as YAML's own plain forms.
``tests/test_bag.py`` checks that PyYAML, ruamel and rosbags read the same document from it as
from the one rosbags writes.
"""
from __future__ import annotations

import json
import re

_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*\Z")
# beyond printable ASCII: escaped, so a character YAML 1.1 takes for a line break (NEL, LS, PS)
# or does not allow raw stays what it is
_NOT_ASCII = re.compile(r"[^\x20-\x7e]")


def _escape(ch: str) -> str:
    code = ord(ch)
    return f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}"


def _scalar(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return _NOT_ASCII.sub(lambda m: _escape(m.group()), json.dumps(value, ensure_ascii=False))
    raise TypeError(f"metadata value {value!r} ({type(value).__name__}) has no YAML form here")


def _key(key: str) -> str:
    return key if _PLAIN_KEY.match(key) and key not in ("null", "true", "false", "yes", "no", "on", "off") \
        else _scalar(key)


def _lines(value, indent: int, out: list[str], first_prefix: str | None = None) -> None:
    """``value`` (a non-empty mapping or list) as block YAML lines at ``indent`` spaces; the first
    line begins with ``first_prefix`` instead (a list item's ``- ``)."""
    pad = " " * indent
    prefix = first_prefix if first_prefix is not None else pad
    if isinstance(value, dict):
        items = value.items()
    else:
        items = [(None, v) for v in value]
    for key, v in items:
        head = f"{prefix}{_key(key)}:" if key is not None else f"{prefix}-"
        prefix = pad
        if isinstance(v, (dict, list)) and v:
            if key is None:        # a list item that is itself a mapping or a list: its first line on the dash's
                _lines(v, indent + 2, out, first_prefix=head + " ")
            else:
                out.append(head)
                _lines(v, indent + 2, out)
        else:
            text = ("{}" if isinstance(v, dict) else "[]") if isinstance(v, (dict, list)) else _scalar(v)
            out.append(f"{head} {text}")


def yaml_text(value: dict) -> str:
    """``value`` (mappings with string keys, lists, ints, bools, None and strings) as block YAML."""
    out: list[str] = []
    if value:
        _lines(value, 0, out)
        return "\n".join(out) + "\n"
    return "{}\n"
