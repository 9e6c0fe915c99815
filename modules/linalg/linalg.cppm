module;
export module lagrain.linalg;
