"""Regenerate the audits of the shipped example variants, reports/audit/<name>.md.

    python -m spec_tests.tools.audit_examples [--profile ci] [--out-dir reports/audit]

Every module of ``examples/variants`` (except the shared helpers, ``_*.py``) exports a
variant ``IMPL``; each is audited with :func:`spec_tests.tools.audit.main` as a user would run
``cvp-audit examples.variants.<module>:IMPL``. The known-bad variants exit 1, and so do the correct
but fragile ones (``eq6_normal_equations``, ``eq3_cholesky``: the contract's range of λ, their
verdict naming the fragility); the correct one exits 0; any other status (an import or usage
error) fails this command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from spec_tests.tools import audit

VARIANTS_DIR = Path(__file__).resolve().parents[2] / "examples" / "variants"


def example_targets() -> list[str]:
    return [f"examples.variants.{p.stem}:IMPL" for p in sorted(VARIANTS_DIR.glob("*.py")) if not p.stem.startswith("_")]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="ci", choices=audit.PROFILES)
    parser.add_argument("--out-dir", default="reports/audit")
    args = parser.parse_args(argv)
    targets = example_targets()
    broken = []
    for i, target in enumerate(targets, 1):
        print(f"[{i}/{len(targets)}] {target}", flush=True)
        status = audit.main([target, "--profile", args.profile, "--out-dir", args.out_dir])
        if status not in (0, 1):
            broken.append(target)
    if broken:
        print(f"audit_examples: could not audit {', '.join(broken)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
