from setuptools import setup

setup(cffi_modules=["caic/_build.py:ffibuilder"])
