"""One module per resource; :mod:`service.main` includes their routers."""
