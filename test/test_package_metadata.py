"""package.xml, setup.py and the Python package agree on name and version."""

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import gatgs_ros

REPO = Path(__file__).resolve().parent.parent


def _setup_kwargs():
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setup":
            return {kw.arg: kw.value for kw in node.keywords}
    raise AssertionError("no setup() call in setup.py")


def test_names_and_versions_agree():
    xml = ET.parse(REPO / "package.xml").getroot()
    kwargs = _setup_kwargs()
    assert xml.get("format") == "3"
    assert xml.findtext("name") == "gatgs_ros"
    assert ast.literal_eval(kwargs["version"]) == xml.findtext("version")
    assert gatgs_ros.__version__ == xml.findtext("version")
    msgs = ET.parse(REPO / "msg_defs" / "package.xml").getroot()
    assert msgs.findtext("name") == "gatgs_msgs"
    assert msgs.findtext("version") == xml.findtext("version")


def test_ament_python_layout():
    """An ament_python package with its index marker (test_executables checks the install)."""
    xml = ET.parse(REPO / "package.xml").getroot()
    assert xml.find("export/build_type").text == "ament_python"
    assert (REPO / "resource" / "gatgs_ros").is_file()
