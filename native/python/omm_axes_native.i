/*
 * Python bindings of the axis integrators, against OpenMM's own SWIG declarations and typemaps, so that the
 * classes derive from openmm.Integrator and go into openmm.Context and openmm.app.Simulation as they are.
 * The public Python API is omm_axes.AxisIntegrator and its siblings (omm_axes/openmm/native.py).
 */
%module omm_axes_native

%import(module="openmm") "swig/OpenMMSwigHeaders.i"

%{
/* OpenMM's typemaps read NumPy arrays directly when NumPy can be imported. */
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
static bool ommAxesNumpyImported = false;
static bool isNumpyAvailable() {
    return ommAxesNumpyImported;
}
%}
%init %{
    if (_import_array() >= 0)
        ommAxesNumpyImported = true;
    else
        PyErr_Clear();
%}

%include "swig/typemaps.i"
%include "std_string.i"

%{
#include "OpenMM.h"
#include "OpenMMAmoeba.h"
#include "OpenMMDrude.h"
#include "openmm/RPMDIntegrator.h"
#include "openmm/RPMDMonteCarloBarostat.h"
#include "omm_axes/AxisIntegrator.h"
#include "omm_axes/AxisThermostatIntegrators.h"
#include <exception>

/** The library's build: the OpenMM version it was compiled against. */
static const char* ommAxesOpenMMVersion() {
    return OMM_AXES_SWIG_OPENMM_VERSION;
}
%}

%exception {
    try {
        $action
    } catch (std::exception& e) {
        PyObject* module = PyImport_AddModule("openmm");
        PyObject* exception = module == NULL ? NULL : PyObject_GetAttrString(module, "OpenMMException");
        PyErr_SetString(exception == NULL ? PyExc_RuntimeError : exception, e.what());
        Py_XDECREF(exception);
        SWIG_fail;
    }
}

%typemap(out) std::vector<double> {
    $result = PyList_New($1.size());
    for (size_t i = 0; i < $1.size(); i++)
        PyList_SET_ITEM($result, i, PyFloat_FromDouble($1[i]));
}

const char* ommAxesOpenMMVersion();

%ignore OmmAxes::AxisIntegrator::getBodyData;
%ignore OmmAxes::AxisIntegrator::getBodyVersion;
%ignore OmmAxes::AxisIntegrator::getThermostat;
%ignore OmmAxes::BodyData;

%extend OmmAxes::AxisIntegrator {
    /** The thermostat as a number: 0 none, 1 Langevin, 2 CSVR. */
    int getThermostatKind() const {
        return static_cast<int>(self->getThermostat());
    }
    /** The AxisIntegrator behind an openmm.Integrator (e.g. from XmlSerializer.deserialize), or None. */
    static OmmAxes::AxisIntegrator* cast(OpenMM::Integrator& integrator) {
        return dynamic_cast<OmmAxes::AxisIntegrator*>(&integrator);
    }
}

%include "omm_axes/AxisIntegrator.h"
%include "omm_axes/AxisThermostatIntegrators.h"
