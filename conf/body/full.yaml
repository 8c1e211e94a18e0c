name: full
height: null
