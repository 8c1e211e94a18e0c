name: K
