site_name: bmvsa-ocp
site_description: >-
  Optimal control and trajectory design for a cable-driven joint with two biphasic-media
  variable stiffness actuators
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Getting started: index.md
  - The four uses: uses.md
  - Input files: input-files.md
  - Input-file reference: field-reference.md
  - Output tables: outputs.md
  - Command line: cli.md
  - C code for the target: codegen.md
  - Physics: physics.md
  - Architecture: architecture.md
  - Extending: extending.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
  - API reference:
      - Models: api/models.md
      - OCP transcription: api/ocp.md
      - Controllers: api/control.md
      - Closed-loop simulation: api/sim.md
      - C code generation: api/codegen.md
      - Design studies: api/studies.md
      - Files, runs and checks: api/files.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences:
      # info strings such as `bash long` or `text cli` tell tests/test_docs.py how to run a block
      relaxed_headers: true
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
  - pymdownx.snippets:
      # benchmarks/README.md and CHANGELOG.md are included, not copied
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
