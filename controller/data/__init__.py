"""Package data: the default configuration, the EDS and the system files, shipped in the wheel.

The files here are symbolic links into the project's ``config/`` directory (the one source of
truth); building a wheel copies their contents. Read them with ``importlib.resources``
(``controller.config_paths.packaged``), never by a path relative to the checkout.
"""
