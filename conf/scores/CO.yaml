name: CO
