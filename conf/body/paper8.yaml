name: paper8
height: null
