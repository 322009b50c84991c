"""Package discovery: the top-level folders install under one import name.

`common/`, `server/` and `client/` stay at the top of the repository, but are
imported as `lipsynch.common`, `lipsynch.server` and `lipsynch.client`, so
that nothing installs a bare `common` or `server` into site-packages.
"""

from setuptools import find_packages, setup

ROOTS = {"common": "lipsynch.common", "server": "lipsynch.server", "client": "lipsynch.client"}

packages: list[str] = []
package_dir: dict[str, str] = {}
for folder, name in ROOTS.items():
    packages.append(name)
    package_dir[name] = folder
    packages.extend(f"{name}.{sub}" for sub in find_packages(folder))

setup(packages=packages, package_dir=package_dir)
