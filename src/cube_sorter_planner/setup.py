"""ament_python package cube_sorter_planner; console scripts go to lib/cube_sorter_planner so that `ros2 run` finds them."""
from setuptools import find_packages, setup

PACKAGE = "cube_sorter_planner"

# Executables: `ros2 run cube_sorter_planner <name>`.
ENTRY_POINTS = [
    "planner_node = cube_sorter_planner.planner_node:main",
    "coordinator_node = cube_sorter_planner.coordinator_node:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, PACKAGE + ".*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cube_sorter developers",
    maintainer_email="cube-sorter-dev@example.org",
    description=open("package.xml", encoding="utf-8").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": ENTRY_POINTS},
)
