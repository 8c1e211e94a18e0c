name: PO
