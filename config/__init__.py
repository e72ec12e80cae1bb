"""The files shipped with mecanum-hil: scenarios, example sweeps and the project's DBC.

Installed, this folder is the package ``mecanum_hil.config`` (linked as mecanum_hil/config);
``mecanum_hil.mecanum.catalog`` finds its files by name.
"""
