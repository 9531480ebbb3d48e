# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install`.
# Local hooks run the tools the test extra installs (pip install -e ".[test]"),
# so the checks are the ones CI runs, at the same versions, with no download.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (errors, imports, pyupgrade, bugbear, simplify, complexity)
        entry: ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy (the package outside the core; pyproject.toml [tool.mypy])
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
        files: ^quadsmc/
      - id: fast-tier-collects
        name: the test suite collects with strict markers
        entry: python -m pytest --collect-only -q
        language: system
        pass_filenames: false
        files: ^tests/
