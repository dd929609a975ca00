"""ament_python package cube_sorter_vision: everything is declared in setup.cfg."""
from setuptools import setup

setup()
