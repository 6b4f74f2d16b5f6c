from setuptools import setup

setup(name="cyl_pkg", packages=["cyl_pkg"],
      entry_points={"console_scripts": ["node = cyl_pkg.node:main"]})
