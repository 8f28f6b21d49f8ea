"""package.xml files: well formed, format 3, with the fields ament and colcon need."""

import os
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = {
    'package.xml': ('vibrobot_ros', 'ament_python'),
    'msg_defs/package.xml': ('vibrobot_interfaces', 'ament_cmake'),
    'msg_defs/tf2_msgs_fallback/package.xml': ('tf2_msgs', 'ament_cmake'),
}


@pytest.mark.linter
@pytest.mark.xmllint
@pytest.mark.parametrize('path', sorted(PACKAGES))
def test_package_xml(path):
    name, build_type = PACKAGES[path]
    root = ET.parse(os.path.join(ROOT, path)).getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3', f'{path}: format must be 3'
    assert root.findtext('name') == name
    for tag in ('version', 'description', 'maintainer', 'license'):
        assert (root.findtext(tag) or '').strip(), f'{path}: <{tag}> missing or empty'
    assert root.find('maintainer').get('email'), f'{path}: <maintainer> needs email='
    assert root.findtext('export/build_type') == build_type
    if build_type == 'ament_cmake':
        assert root.findtext('member_of_group') == 'rosidl_interface_packages'


@pytest.mark.linter
@pytest.mark.xmllint
@pytest.mark.parametrize('path', sorted(PACKAGES))
def test_catkin_pkg_accepts(path):
    """Parse as colcon and ament do (catkin_pkg validates the format-3 rules)."""
    from catkin_pkg.package import parse_package
    package = parse_package(os.path.join(ROOT, path))
    package.validate()
    assert package.name == PACKAGES[path][0]
    assert package.package_format == 3
