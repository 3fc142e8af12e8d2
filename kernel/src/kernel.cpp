// The Python module softtip_pin._kernel (its Python side: softtip_pin/kernel.py). Each binding file
// exposes what it binds; this file only assembles them.
#include "expose.hpp"

NB_MODULE(_kernel, m) {
  m.doc() = "softtip-pin's compiled closed-loop kernel (C++ over Pinocchio). Use it through softtip_pin.simulate.";
  namespace py = softtip::python;
  py::expose_model(m);
  py::expose_plant(m);
  py::expose_controllers(m);
  py::expose_simulate(m);
  py::expose_batch(m);
}
