"""ament_python package cube_sorter_planner: everything is declared in setup.cfg."""
from setuptools import setup

setup()
