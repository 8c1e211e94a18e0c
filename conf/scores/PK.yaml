name: PK
