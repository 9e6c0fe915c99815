module;
export module lagrain.output;
