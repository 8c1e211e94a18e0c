# A capture folder in the layout of dataset-format.md: capture=folder capture.path=DIR
path: ???
preset: null
