name: OK
