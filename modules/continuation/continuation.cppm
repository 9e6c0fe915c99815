module;
export module lagrain.continuation;
