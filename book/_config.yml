# Jupyter Book 1 configuration for the lander replication book.
#
# The book is built from notebooks that papermill has already executed (into book/notebooks/),
# so Jupyter Book never runs code itself. It must also build and display fully offline:
# no launch or repository buttons, no analytics, no web fonts, and MathJax served from the
# book itself (see _vendor/mathjax/README.md). `python -m lander.book_checks offline|browser`
# verifies the built HTML.

title: "lander: replicating EQLM onboard guidance for Mars powered descent"
author: The lander replication team
copyright: "2026"
logo: ""

# Only the pages listed in _toc.yml are built; everything else in book/ is ignored.
only_build_toc_files: true
exclude_patterns: [_build, _vendor, "**.ipynb_checkpoints", Thumbs.db, .DS_Store]

execute:
  execute_notebooks: "off"

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - dollarmath

html:
  favicon: ""
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  extra_footer: ""
  home_page_in_navbar: true
  baseurl: ""
  announcement: ""
  analytics:
    google_analytics_id: ""
    plausible_analytics_domain: ""
    plausible_analytics_url: ""
  comments:
    hypothesis: false
    utterances: false

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

# No repository: Jupyter Book's default points at its own GitHub repository.
repository:
  url: ""
  path_to_book: ""
  branch: main

latex:
  use_jupyterbook_latex: false

sphinx:
  config:
    # Jupyter Book's default extension list minus sphinx_thebe (live code via Binder, which
    # an offline book cannot use). With Sphinx 7.4 sphinx_thebe's inline script is emitted
    # twice on every page, and its `const THEBE_JS_URL` then throws a SyntaxError in the
    # console. This list replaces Jupyter Book's (sphinx_multitoc_numbering is still appended
    # by Jupyter Book), so add any further extension here, not under extra_extensions.
    extensions:
      - sphinx_togglebutton
      - sphinx_copybutton
      - myst_nb
      - jupyter_book
      - sphinx_comments
      - sphinx_external_toc
      - sphinx.ext.intersphinx
      - sphinx_design
      - sphinx_book_theme
    # MathJax 3 from the vendored copy: html_extra_path copies _vendor/* to the output root
    # (so the file lands at mathjax/tex-svg-full.js), and Sphinx prefixes mathjax_path with
    # "_static/" and then makes it relative to each page.
    # generated/html/ holds the CSV file of every table and figure (lander.book.kit.datafiles,
    # written while the notebooks run): copied to the output root as data/<page>/<name>.csv.
    html_extra_path: [_vendor, generated/html]
    mathjax_path: ../mathjax/tex-svg-full.js
    # myst-nb would otherwise add require.js and the ipywidgets manager from CDNs to any
    # notebook that carries widget state.
    nb_ipywidgets_js: {}
    # Markdown outputs (captions, generated prose) are parsed as MyST, so $math$ renders.
    nb_render_markdown_format: myst
    # No theme chrome that links or loads from elsewhere.
    html_theme_options:
      search_bar_text: "Search this book..."
      use_download_button: true
      use_fullscreen_button: true
      use_source_button: false
      use_repository_button: false
      use_edit_page_button: false
      use_issues_button: false
      launch_buttons: {}
      icon_links: []
      analytics: {}
    # Without a default, pydata-sphinx-theme logs "Got invalid theme mode" to the console
    # on a reader's first visit (nothing in localStorage yet).
    html_context:
      default_mode: light
    # No automatic "Table 1" / "Figure 1" numbers: they would clash with the paper's own
    # numbering, which every caption cites.
    numfig: false
    # Never reach out for intersphinx inventories.
    intersphinx_mapping: {}
    intersphinx_disabled_reftypes: ["*"]
