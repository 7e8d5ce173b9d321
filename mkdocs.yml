# The manual under docs/, built with mkdocs 1.6 (in the [dev] extra):
#   .venv/bin/mkdocs build --strict     -> build/site/
# strict turns every warning into an error, and the validation below makes a broken
# link, a link to a missing anchor, an absolute link or a page left out of the nav a
# warning, so the build fails on any of them.
site_name: pepper-app
site_description: A behaviour-tree runtime for an emotion-aware, personalised Pepper robot
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: readthedocs
  navigation_depth: 3
markdown_extensions:
  - toc:
      permalink: false
  - tables
  - fenced_code
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Set-up and tests: setup.md
  - Command-line reference: cli.md
  - Architecture: architecture.md
  - Running a study: study.md
  - Several robots, one model server: fleet.md
  - What the robot says: dialogue.md
  - Replies to plain lines: replies.md
  - "Live turns: filler, deadline, first word": live-turns.md
  - Results and benchmarks: results.md
  - Reliability: reliability.md
