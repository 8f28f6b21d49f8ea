"""package.xml files: well formed, format 3, with the fields ament and colcon need."""

import os
import shutil
import subprocess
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
@pytest.mark.skipif(shutil.which('xmllint') is None, reason='xmllint not installed')
def test_xmllint():
    paths = [os.path.join(ROOT, p) for p in sorted(PACKAGES)]
    result = subprocess.run(['xmllint', '--noout', '--nonet', *paths],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
