# ament_python: the package's metadata, entry points and data files are declared in setup.cfg
from setuptools import setup

setup()
