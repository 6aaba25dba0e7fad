# Table of contents. The notebooks are written to book/notebooks/ by papermill during the
# build (that folder is generated, not committed).
format: jb-book
root: intro
chapters:
  - file: notebooks/01_environment
  - file: notebooks/02_demonstrations
  - file: notebooks/03_pretraining
  - file: notebooks/04_eqlm_selection
  - file: notebooks/05_pareto
  - file: notebooks/06_offline_online
  - file: notebooks/07_init_study
  - file: notebooks/08_timing
  - file: notebooks/09_gap
  - file: notebooks/10_leaves_open
  - file: notebooks/11_report
  - file: notebooks/12_provenance
  - file: notebooks/13_reproducing
