"""`hil lab export`: the exporter configuration names every device of the rig by slot, and labgrid reads it."""

from __future__ import annotations

import yaml
from labgrid.remote.config import ResourceConfig

from hil.cli import main
from hil.lab.export import exporter_config
from hil.lab.layout import Layout
from hil.rig import load_rig


def parsed(text: str, tmp_path) -> dict:
    path = tmp_path / "exporter.yaml"
    path.write_text(text)
    return ResourceConfig(str(path)).data           # as labgrid-exporter reads it (Jinja2, then YAML)


def test_an_emulated_rig_is_one_place_of_served_ports(tmp_path):
    rig = load_rig("rigs/lab-emulated.toml")
    data = parsed(exporter_config(rig, host="127.0.0.1", base_port=21000, robot_host="127.9.9.9"), tmp_path)
    group = data["lab-emulated"]
    layout = Layout(21000, 6)
    for k in range(6):
        assert group[f"slot{k}-cli"] == {"cls": "NetworkSerialPort", "host": "127.0.0.1", "port": layout.cli(k),
                                         "speed": 115200, "protocol": "rfc2217"}
        assert group[f"slot{k}-data"]["port"] == layout.data(k) and group[f"slot{k}-data"]["speed"] == 921600
    assert group["sequencer"]["port"] == layout.sequencer and group["ports"]["port"] == layout.portlist
    assert group["robot"] == {"cls": "NetworkService", "address": "127.9.9.9", "port": 30004, "username": "root"}
    assert group["emulation"]["port"] == layout.emulation
    assert not any(name.startswith("hub-port") for name in group)


def test_a_bench_rig_exports_usb_ports_by_location_and_the_hubs_power(tmp_path):
    rig = load_rig("rigs/bench.toml")
    group = parsed(exporter_config(rig, host="bench-01.lab", base_port=20500, serial="usb"), tmp_path)["bench-01"]
    assert group["slot2-cli"] == {"cls": "USBSerialPort", "match": {"@sys_name": "1-2.3:1.0"}, "speed": 115200}
    assert group["slot2-data"]["match"] == {"@sys_name": "1-2.3:1.1"}
    assert group["hub-port7"] == {"cls": "USBPowerPort", "match": {"sys_name": "1-2:1.0"}, "index": 7}
    assert group["sequencer"]["address"] == "bench-01.lab" and "emulation" not in group


def test_the_header_says_how_to_make_the_place(capsys):
    assert main(["lab", "export", "rigs/bench.toml", "--place", "ring-a"]) == 0
    out = capsys.readouterr().out
    assert "labgrid-client -p ring-a add-match '*/ring-a/*'" in out
    assert "set-tags rig=bench board=ring6 hil=ring" in out
    assert yaml.safe_load(out)["ring-a"]["slot0-cli"]["cls"] == "NetworkSerialPort"


def test_bad_options_are_one_line(capsys):
    assert main(["lab", "export", "rigs/emulated.toml", "--serial", "usb"]) == 2
    assert "--serial usb needs a bench rig" in capsys.readouterr().err
    assert main(["lab", "export", "rigs/emulated.toml", "--base-port", "80"]) == 2
    assert "--base-port" in capsys.readouterr().err
