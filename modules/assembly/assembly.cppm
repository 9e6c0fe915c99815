module;
export module lagrain.assembly;
