name: ci

on:
  push:
    branches: [main]
  pull_request:

jobs:
  test:
    runs-on: ubuntu-latest
    strategy:
      fail-fast: false
      matrix:
        python-version: ["3.10", "3.11", "3.12"]
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: ${{ matrix.python-version }}
          cache: pip
      - name: Install CPU torch
        # PyPI's default Linux torch wheel is a multi-GB CUDA build; CI needs the CPU one.
        run: python -m pip install "torch>=2.4,<2.14" --index-url https://download.pytorch.org/whl/cpu
      - name: Install
        run: python -m pip install -e ".[dev]" && python -m pip check
      - name: Lint
        run: ruff check . && ruff format --check .
      - name: Test
        run: python -m pytest
