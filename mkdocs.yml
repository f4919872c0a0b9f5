site_name: rtdst
site_description: Real-time dynamic substructure testing of soil-adjacent-structure systems by the branch mode method
repo_name: rtdst
docs_dir: docs
nav:
  - Home: index.md
  - Design of record: design.md
  - API reference:
      - rtdst: api/rtdst.md
      - host: api/host.md
      - config: api/config.md
      - substructures: api/substructures.md
      - branch: api/branch.md
      - motion: api/motion.md
      - solvers: api/solvers.md
      - lab: api/lab.md
      - realtime: api/realtime.md
      - results: api/results.md
      - campaign: api/campaign.md
      - report: api/report.md
theme:
  name: mkdocs
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
