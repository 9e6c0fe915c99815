module;
export module lagrain.energies;
