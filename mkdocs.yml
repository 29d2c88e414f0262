# The docs site: `make docs` builds it strictly into build/site (a broken link or a page outside the nav fails).
site_name: radar-ring-hil
site_description: Hardware-in-the-loop suite for a six-radar safety ring on a UR10
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: mkdocs
  navigation_depth: 3
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/argparse_reference.py
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - attr_list
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
nav:
  - Getting started: index.md
  - Guides:
      - Validating radar configurations: guides/validating-cfgs.md
      - Radar drivers and captures: guides/radar-drivers.md
      - Recordings for ROS 2 and Foxglove: guides/recordings.md
      - Radar emulator: guides/radar-emulator.md
      - Emulator calibration: guides/emulator-calibration.md
      - Ring bring-up: guides/bring-up.md
      - Robot emulator and link: guides/robot-link.md
      - Safety path: guides/safety-path.md
      - Safety channel on CAN: guides/can.md
      - Boot sequencer firmware: guides/firmware.md
      - Board tools: guides/board-tools.md
      - "Many rigs: labgrid places": guides/labgrid.md
      - Writing tests with the plugin: guides/writing-tests.md
      - Scenarios and the demo: guides/scenarios.md
  - Reference:
      - Commands:
          - hil cfg: reference/commands/cfg.md
          - hil capture: reference/commands/capture.md
          - hil emulate: reference/commands/emulate.md
          - hil rig: reference/commands/rig.md
          - hil safety: reference/commands/safety.md
          - hil demo: reference/commands/demo.md
          - hil can: reference/commands/can.md
          - hil lab: reference/commands/lab.md
          - pcb-tools: reference/commands/pcb-tools.md
      - Exit codes: reference/exit-codes.md
      - Make targets and environment: reference/make.md
      - Configuration files: reference/configuration.md
      - Faults: reference/faults.md
      - Layout: reference/layout.md
      - API:
          - Radar: api/radar.md
          - Rig and bring-up: api/rig.md
          - Robot link: api/robot.md
          - Safety path: api/safety.md
          - CAN channel: api/can.md
          - Scenarios: api/scenarios.md
          - Test fixtures: api/fixtures.md
  - Design and safety argument:
      - "Speed and separation monitoring": design/ssm.md
      - What a safety assessment must accept: design/safety-argument.md
      - Restart interlock: design/restart-interlock.md
  - Measurements:
      - measurements/index.md
      - Frame decoding: measurements/decode.md
      - Capture statistics: measurements/capture-stats.md
      - Radar emulator jitter: measurements/emulator-jitter.md
      - Ring bring-up: measurements/bring-up.md
      - Sequencer firmware: measurements/sequencer-firmware.md
      - Robot link: measurements/robot-link.md
      - Safety path: measurements/safety-path.md
      - Stop latency: measurements/stop-latency.md
      - Soak: measurements/soak.md
      - CAN channel: measurements/can.md
      - SSM productivity: measurements/ssm-productivity.md
      - Tracker velocity: measurements/tracker-velocity.md
      - Restart interlock: measurements/restart-interlock.md
      - Command start-up: measurements/cli.md
      - The suite's time: measurements/suite-time.md
      - Suite stability: measurements/suite-stability.md
