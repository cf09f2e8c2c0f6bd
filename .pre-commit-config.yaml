# The checks .ci/run makes, before each commit: `pip install -e ".[dev]" && pre-commit install`.
# Local hooks (language: system) use the tools of your environment, so nothing is fetched.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy confounded_envs
        entry: mypy confounded_envs
        language: system
        pass_filenames: false
        files: ^confounded_envs/
      - id: mypy-potentials
        name: mypy potentials
        entry: mypy potentials
        language: system
        pass_filenames: false
        files: ^(confounded_envs|potentials)/
      - id: doctests
        name: doctests
        entry: python -m pytest -q -p no:cacheprovider --doctest-modules confounded_envs potentials
        language: system
        pass_filenames: false
        files: ^(confounded_envs|potentials)/
      - id: file-sizes
        name: no file over 2 MB outside confounded_envs/pretrained/
        entry: python scripts/check_file_sizes.py
        language: system
