int kx__placeholder_core;
