name: PCOK
