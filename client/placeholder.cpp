// placeholder until the client sources land
