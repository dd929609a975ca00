"""ament_python package cube_sorter_vision; console scripts go to lib/cube_sorter_vision so that `ros2 run` finds them."""
from setuptools import find_packages, setup

PACKAGE = "cube_sorter_vision"

# Executables: `ros2 run cube_sorter_vision <name>`.
ENTRY_POINTS = [
    "camera_node = cube_sorter_vision.camera_node:main",
    "marker_detector_node = cube_sorter_vision.marker_detector_node:main",
    "calibrate_camera = cube_sorter_vision.calibrate_camera:main",
    "calibrate_hand_eye = cube_sorter_vision.calibrate_hand_eye:main",
    "verify_calibration = cube_sorter_vision.verify_calibration:main",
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
