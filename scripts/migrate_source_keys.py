"""One-time migration (issue 17) of committed run records from source-hash keys to behaviour keys.

Before, a run's key hashed ``{"kind", "params", "inputs", "code": code_version}`` with
``code_version`` the SHA-256 of 11 whole modules' source; now it hashes the declared behaviour
versions of the components the run uses (``uarl.behaviour``). For every record under
``results/<profile>/runs/`` this script

1. verifies the old key from the manifest's own fields (so the record is what it says it is),
2. checks that the study's parameters give exactly the recorded parameters,
3. verifies every recorded file's hash (``uarl.records.verify``),
4. writes the new key into the manifest (the old one kept under ``key_history``) and renames
   the folder ``<name>-<old key>`` -> ``<name>-<new key>``; the logs are not touched;
5. rewrites the committed examples (``results/<profile>/examples/*.npz``: Figs. 5/6 and the
   animations) to name their runs by the new keys (their arrays untouched);
6. writes ``inputs.json`` beside the records: the input identities the study's runs read (all
   records must name the same ones), so that records-only readers take exactly those.

    python scripts/migrate_source_keys.py paper     # idempotent: migrated records are skipped
"""

from __future__ import annotations

import sys
from pathlib import Path

from uarl import artifacts, config, pipeline, records
from uarl.paths import paths


def migrate(profile: str) -> int:
    study, P = config.load(profile), paths(profile)
    moved = 0
    for m in sorted(Path(P.records).glob(f"*/{artifacts.MANIFEST}")):
        man = artifacts.read_json(m)
        if "code_version" not in man:
            continue  # already keyed by behaviour
        old = artifacts.digest({"kind": man["kind"], "params": man["params"], "inputs": man["inputs"],
                                "code": man["code_version"]})[:12]
        if old != man["key"]:
            raise SystemExit(f"{m}: its fields do not give its key {man['key']!r} (got {old!r}): not migrated")
        cond, seed = man["name"].rsplit("_seed", 1)
        c = study.condition(cond)
        art = pipeline.rl_run(study, P, c, int(seed), {k: records._Recorded(v) for k, v in man["inputs"].items()})
        if artifacts.canonical(art.params) != man["params"]:
            raise SystemExit(f"{m}: the parameters of profile {profile!r} differ from the recorded ones: not migrated")
        records.verify(m.parent, man["key"])  # every file as recorded
        history = man.pop("key_history", [])
        history.append({"key": man["key"], "scheme": "source: SHA-256 of code_modules' files (code_version)",
                        "code_version": man.pop("code_version"), "code_modules": man.pop("code_modules")})
        man.update(key=art.key, behaviour=art.behaviour, key_history=history)
        artifacts.write_json(m, man)
        target = m.parent.parent / art.dir.name
        m.parent.rename(target)
        records.verify(target, art.key)
        moved += 1
    named: dict = {}
    for m in sorted(Path(P.records).glob(f"*/{artifacts.MANIFEST}")):
        for k, v in artifacts.read_json(m)["inputs"].items():
            if named.setdefault(k, v) != v:
                raise SystemExit(f"{m}: names {k}={v!r}, other records {named[k]!r}: no single set of inputs to lock")
    records.lock_inputs(study, P.records, named)
    migrate_examples(Path(P.records).parent / "examples", Path(P.records))
    return moved


def migrate_examples(directory: Path, root: Path) -> int:
    """Old run key -> new one (from the records' ``key_history``) in every example's meta."""
    import json

    import numpy as np

    new_of = {}
    for m in sorted(root.glob(f"*/{artifacts.MANIFEST}")):
        man = artifacts.read_json(m)
        for old in man.get("key_history", []):
            new_of[old["key"]] = man["key"]
    changed = 0
    for f in sorted(directory.glob("*.npz")):
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files if k != "meta"}
            meta = json.loads(str(z["meta"]))
        keys = [k for k in str(meta.get("key", "")).split(",") if k]
        if not any(k in new_of for k in keys):
            continue
        meta["key"] = ",".join(sorted({new_of.get(k, k) for k in keys}))
        rename = lambda run: run.rsplit("-", 1)[0] + "-" + new_of.get(run.rsplit("-", 1)[1], run.rsplit("-", 1)[1])  # noqa: E731
        if "run" in meta:
            meta["run"] = rename(meta["run"])
        if "runs" in meta:
            meta["runs"] = [rename(r) for r in meta["runs"]]
        artifacts.save_npz(f, **arrays, meta=np.array(json.dumps(meta, sort_keys=True)))
        changed += 1
    return changed


if __name__ == "__main__":
    print(f"{migrate(sys.argv[1] if len(sys.argv) > 1 else 'v1')} records migrated")
