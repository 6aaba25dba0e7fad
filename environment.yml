# Conda (conda-forge) environment with the same packages and ranges as pyproject.toml
# (runtime + dev extra); tests/test_config.py checks that the two lists agree.
# torch is installed by pip at exactly 2.13.0, as on the project's machines.
name: lander
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy>=1.26,<3
  - scipy>=1.11,<2
  - gymnasium>=1.0,<2
  - casadi>=3.8,<3.9
  - matplotlib>=3.8,<4
  - pandas>=2.1,<3
  - tqdm>=4.66,<5
  - papermill>=2.5,<3
  - jupyter-book>=1.0.4,<2
  - ipykernel>=6.25,<8
  - jupytext>=1.16,<2
  - threadpoolctl>=3.1,<4
  - pytest>=8,<10
  - ruff>=0.6,<1
  - hypothesis>=6.100,<7
  - pip
  - pip:
      - torch==2.13.0
      - playwright>=1.66,<2  # the browser check (drives the system's Chromium)
      - -e .
# optional: the Ray backend (lander --backend ray) is `pip install -e ".[ray]"` (ray[default]>=2.61,<3)
