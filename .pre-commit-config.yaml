# pre-commit hooks (https://pre-commit.com): `pre-commit install` once, then they run on every
# commit. Local hooks only: each runs a tool of the project's .venv (`make setup` installs it),
# so nothing is fetched from the network and the versions are those pinned in pyproject.toml.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (make typecheck, as in make lint)
        entry: make --no-print-directory typecheck
        language: system
        types_or: [python, pyi]
        pass_filenames: false
        require_serial: true
