"""Writing the repaired mission (``--fix ... --out FIXED.yaml``): :func:`write_fixed`.

ruamel.yaml's round trip edits only the changed keys: every other line of the source (comments,
order, flow style) is kept byte for byte, and each changed key gets a comment before it with
its old value, the new one and the condition it fixes. The text is loaded back with fleetctl's
own loader and re-checked before anything is written; the source is never overwritten.
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

from fleetctl.certify.evaluate import certify
from fleetctl.errors import UsageError


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict) and "box" in v:
        return "box " + _short(v["box"])
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_short(e) for e in v) + "]"
    return "default" if v is None else str(v)


def _is_flow(node) -> bool:
    fa = getattr(node, "fa", None)
    return bool(fa is not None and fa.flow_style())


def _flow_like(old, new):
    """``new`` as ruamel nodes, in flow style where ``old`` was (lists always: they are rows)."""
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(new, dict):
        cm = CommentedMap()
        for k, v in new.items():
            cm[k] = _flow_like(old.get(k) if isinstance(old, dict) else None, v)
        if old is None or _is_flow(old):
            cm.fa.set_flow_style()
        return cm
    if isinstance(new, list):
        cs = CommentedSeq()
        for k, v in enumerate(new):
            o = old[k] if isinstance(old, list) and k < len(old) else (old[0] if isinstance(old, list) and old else None)
            cs.append(_flow_like(o, v))
        cs.fa.set_flow_style()
        return cs
    return new


def _apply(doc, path: str, new, why: str) -> None:
    from ruamel.yaml.comments import CommentedMap

    keys = path.split(".")
    node = doc
    chain = []  # (map, key, depth)
    for depth, k in enumerate(keys[:-1]):
        if k not in node or node[k] is None:
            node[k] = CommentedMap()
            node[k].fa.set_flow_style()
        chain.append((node, k, depth))
        node = node[k]
    last = keys[-1]
    old = node.get(last) if isinstance(node, dict) else None
    node[last] = _flow_like(old, new)
    chain.append((node, last, len(keys) - 1))
    # the comment goes before the deepest key that sits in a block-style map
    target = chain[0]
    for mp, k, depth in chain:
        if _is_flow(mp):
            break
        target = (mp, k, depth)
    mp, k, depth = target
    mp.yaml_set_comment_before_after_key(k, before=why, indent=2 * depth)


def write_fixed(src: str | Path, out: str | Path, rep) -> str:
    """Write the repaired mission of ``rep`` (a :class:`~fleetctl.certify.repair.Repair`) to
    ``out``: the source file with only the changed keys edited and a comment on each change.
    Returns the text written; raises UsageError (nothing written) when the text, loaded back,
    does not pass the check."""
    from ruamel.yaml import YAML

    from fleetctl.mission.loader import load_mission

    src, out = Path(src), Path(out)
    yaml = YAML()
    yaml.preserve_quotes = True
    yaml.width = 4096
    doc = yaml.load(src.read_text(encoding="utf-8"))
    for ch in rep.changes:
        for path, new in ch["new"].items():
            why = (f"fleetctl check --fix: {path} {_short(ch['old'].get(path))} -> {_short(new)} "
                   f"({ch['text']}; fixes: {ch['condition']})")
            _apply(doc, path, new, why)
    buf = io.StringIO()
    yaml.dump(doc, buf)
    new_text = buf.getvalue()
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, encoding="utf-8") as fh:
        fh.write(new_text)
        tmp = Path(fh.name)
    try:
        rep2 = certify(load_mission(tmp))
    finally:
        tmp.unlink(missing_ok=True)
    if not rep2.all_hold:
        raise UsageError(f"--fix: the repaired mission does not pass the check "
                         f"({'; '.join(c.name for c in rep2.failed)}); not written")
    out.write_text(new_text, encoding="utf-8")
    return new_text
