name: PCO
