# The embedded default scene (generated on first use, cached), or a folder with capture.path=DIR.
path: null
preset: null
