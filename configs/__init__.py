"""Package data (installed as ``ugv_common.configs``): YAML presets, the rule table and Tables 2-3.

Read them with :func:`ugv_common.resources.config_path`; this file only makes the folder a package.
"""
