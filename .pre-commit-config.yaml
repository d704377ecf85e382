# pre-commit install   (then every commit runs the lint that `nox -s lint` and .ci/run run)
# ruff at the version pinned in constraints.txt (tests/test_lint_config.py checks that the two agree),
# with the rules of pyproject.toml, which both read.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (rules in pyproject.toml)
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        entry: ruff check --force-exclude
        types_or: [python, pyi]
        require_serial: true
