# `pre-commit install` once; every commit then runs the same checks CI runs first (`make lint`).
repos:
  - repo: local
    hooks:
      - id: lint
        name: make lint (ruff, mypy, import contracts)
        entry: make lint
        language: system
        pass_filenames: false
        always_run: true
