"""ament_python package cube_sorter_robot: everything is declared in setup.cfg."""
from setuptools import setup

setup()
