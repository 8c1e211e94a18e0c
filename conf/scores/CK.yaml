name: CK
