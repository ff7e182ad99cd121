"""The README's topic table is the contract in afm_ros/topics.py, not a copy that drifts."""
from rosutil import REPO_ROOT

from afm_ros.topics import markdown_table


def test_readme_topic_table_is_the_contract():
    text = (REPO_ROOT / 'README.md').read_text()
    start = text.index('<!-- BEGIN TOPIC TABLE -->') + len('<!-- BEGIN TOPIC TABLE -->')
    end = text.index('<!-- END TOPIC TABLE -->')
    assert text[start:end].strip() == markdown_table().strip()
