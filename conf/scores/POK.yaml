name: POK
