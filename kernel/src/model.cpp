// The robot model crossing: Python sends model.saveToString(), read back here. The one translation
// unit that includes Pinocchio's serialization (slow to compile; rarely changes).
#include <string>

#include "pinocchio/multibody.hpp"
#include "pinocchio/serialization.hpp"

#include "expose.hpp"
#include "objects.hpp"

namespace softtip::python {

pinocchio::Model model_from_string(const std::string &text) {
  pinocchio::Model model;
  model.loadFromString(text);
  return model;
}

void expose_model(nb::module_ &m) {
  m.attr("PINOCCHIO_VERSION") = SOFTTIP_PINOCCHIO_VERSION;  // built against (softtip_pin/kernel.py checks it)
}

}  // namespace softtip::python
