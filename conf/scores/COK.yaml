name: COK
