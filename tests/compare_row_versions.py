"""Rows of two code versions in one rows log, compared key by key:
``python tests/compare_row_versions.py FILE.jsonl KEY,KEY,... [SKIP,SKIP,...]``.

For each key (for example ``policy,scenario,seed,num_robots``) present at both versions it
compares every field except ``code_version`` and the SKIP fields (the measured times:
``wall_s``, ``policy_ms_mean``, ``policy_ms_p95``), prints how many keys differ and the first ten.
A rerun of ``make results`` at a new code version is checked against the published rows with it.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict


def main(argv: list[str]) -> int:
    path, keys = argv[0], argv[1].split(",")
    skip = set(argv[2].split(",")) if len(argv) > 2 else set()
    by_version: dict[str, dict[tuple, dict]] = defaultdict(dict)
    with open(path) as f:
        for line in f:
            row = json.loads(line)
            if "provenance" in row or "code_version" not in row:
                continue
            by_version[row["code_version"]][tuple(row.get(k) for k in keys)] = row
    versions = sorted(by_version)
    print({v: len(by_version[v]) for v in versions})
    if len(versions) != 2:
        print("needs rows of exactly two code versions")
        return 2
    a, b = (by_version[v] for v in versions)
    differ = []
    for k in sorted(set(a) & set(b), key=str):
        ra = {f: v for f, v in a[k].items() if f not in skip and f != "code_version"}
        rb = {f: v for f, v in b[k].items() if f not in skip and f != "code_version"}
        if ra != rb:
            differ.append((k, {f: (ra.get(f), rb.get(f)) for f in set(ra) | set(rb) if ra.get(f) != rb.get(f)}))
    print(f"{len(set(a) & set(b))} common keys, {len(differ)} differ")
    for d in differ[:10]:
        print(d)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
