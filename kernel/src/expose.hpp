// One expose function a binding file (Crocoddyl's habit); kernel.cpp's NB_MODULE calls them in this order.
#pragma once
#include <nanobind/nanobind.h>

namespace softtip::python {

void expose_model(nanobind::module_ &m);        // model.cpp: the robot model crossing
void expose_plant(nanobind::module_ &m);        // plant.cpp: Plant, make_plant
void expose_controllers(nanobind::module_ &m);  // controllers.cpp: Controller, make_controller
void expose_simulate(nanobind::module_ &m);     // simulate.cpp: run, Plant.floor_us_per_step (after the plant)
void expose_batch(nanobind::module_ &m);        // batch.cpp: run_batch, many rollouts on C++ threads

}  // namespace softtip::python
