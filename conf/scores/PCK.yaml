name: PCK
