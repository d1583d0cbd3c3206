# Install with: pip install pre-commit && pre-commit install
# The hooks run the project's own ruff and mypy (from the dev extra), nothing fetched.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: python -m ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy coopmanip
        entry: python -m mypy coopmanip
        language: system
        types: [python]
        pass_filenames: false
