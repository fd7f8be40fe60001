# The documentation site: `pip install '.[docs]' && mkdocs build --strict` (tests/test_docs.py builds it too).
# The configuration and command-line references are generated at build time by docs/gen_reference.py.
site_name: pvtol-mav
site_description: The PVTOL nested-saturation controller as a MAVLink offboard component, with its own SITL
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_reference.py

# the generator and the benchmarks' report are not pages of their own (the performance page includes the report)
exclude_docs: |
  gen_reference.py
  performance/measured.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.tasklist
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true

nav:
  - Home: index.md
  - Tutorials:
      - "Your first flight: the demo": tutorials/demo.md
      - Flying the real SITLs (PX4, ArduPilot): tutorials/real-sitl.md
      - Your own drone, from a companion computer: tutorials/companion.md
      - Telemetry and commands over MQTT: tutorials/mqtt.md
      - Docker compose: tutorials/docker.md
  - "Safety: who commands the vehicle": safety.md
  - Guides:
      - How a flight goes: guide/flight.md
      - The built-in SITL: guide/builtin-sitl.md
      - The numerical simulation: guide/simulation.md
      - Fault campaign: guide/campaign.md
      - Gain tuning: guide/tuning.md
      - Gain schedule: guide/schedule.md
      - Fuzzing: guide/fuzzing.md
  - Reference:
      - Configuration: reference/configuration.md
      - Command line: reference/cli.md
      - Troubleshooting: troubleshooting.md
      - What is here: architecture.md
      - The lockstep contract: lockstep.md
  - Results:
      - The chapter's results, reproduced: results.md
      - The built-in SITL against the real SITLs: fidelity.md
      - Performance: performance/index.md
      - What the tests show: testing.md
