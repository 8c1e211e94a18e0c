name: PC
