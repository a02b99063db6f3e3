// The per-vehicle calls of the step loop made in C++ (ocbf_traffic.sim.session, _Bridge).
//
// The Python module libsumo is SUMO itself linked into one library (_libsumo.so), whose
// C++ API (libsumo::Vehicle::getSpeed, ...) is exported. Through SWIG each getter costs
// about 0.4 us per vehicle (argument and result conversion, a Python call); the same C++
// functions called here cost about 0.1 us. They are looked up by name in the library
// Python already loaded, so this is the same SUMO instance and every value is the same
// double: nothing of SUMO is re-implemented, only the loop over the vehicles moved.
//
// A Python extension module, built by session.py with the system's C++ compiler.

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>

#include <cstring>
#include <exception>
#include <string>
#include <unordered_map>
#include <vector>

namespace {

using IdsFn = std::vector<std::string> (*)();
using StrFn = std::string (*)(const std::string&);
using DblFn = double (*)(const std::string&);
using SetFn = void (*)(const std::string&, double);
using TimeFn = double (*)();

IdsFn ids_of;
StrFn lane_of;
DblFn lane_pos_of, speed_of, accel_of, fuel_of;
SetFn set_speed;
TimeFn time_of;
IdsFn departed_of, arrived_of;

// Vehicle id -> demand index, lane id -> lane code (index() sets them; others: n_lanes).
std::unordered_map<std::string, long> vehicle_index, lane_index;
long n_lanes = -1;  // -1: no index, read() codes nothing
// The str objects index() was given, by index and code (owned references): read() hands
// out these instead of a new str per vehicle and lane each step.
std::vector<PyObject*> vehicle_str, lane_str;

// The Itanium C++ ABI names (GCC's cxx11 std::string) of libsumo's static functions.
#define SUMO_ID "RKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEE"
const char* const NAMES[] = {
    "_ZN7libsumo7Vehicle9getIDListB5cxx11Ev",
    "_ZN7libsumo7Vehicle9getLaneIDE" SUMO_ID,
    "_ZN7libsumo7Vehicle15getLanePositionE" SUMO_ID,
    "_ZN7libsumo7Vehicle8getSpeedE" SUMO_ID,
    "_ZN7libsumo7Vehicle15getAccelerationE" SUMO_ID,
    "_ZN7libsumo7Vehicle18getFuelConsumptionE" SUMO_ID,
    "_ZN7libsumo7Vehicle8setSpeedE" SUMO_ID "d",
    "_ZN7libsumo10Simulation7getTimeEv",
    "_ZN7libsumo10Simulation17getDepartedIDListB5cxx11Ev",
    "_ZN7libsumo10Simulation16getArrivedIDListB5cxx11Ev",
};

// std::strings of a Python list of str (vehicle ids); false with a Python error set.
bool names_of(PyObject* list, std::vector<std::string>& out) {
    if (!PyList_Check(list)) {
        PyErr_SetString(PyExc_TypeError, "ids: a list of str");
        return false;
    }
    const Py_ssize_t n = PyList_GET_SIZE(list);
    out.clear();
    out.reserve(n);
    for (Py_ssize_t i = 0; i < n; ++i) {
        Py_ssize_t len = 0;
        const char* p = PyUnicode_AsUTF8AndSize(PyList_GET_ITEM(list, i), &len);
        if (p == nullptr) return false;
        out.emplace_back(p, len);
    }
    return true;
}

PyObject* str_list(const std::vector<std::string>& names) {
    PyObject* out = PyList_New(static_cast<Py_ssize_t>(names.size()));
    if (out == nullptr) return nullptr;
    for (size_t i = 0; i < names.size(); ++i) {
        PyObject* s = PyUnicode_DecodeUTF8(names[i].data(), names[i].size(), nullptr);
        if (s == nullptr) {
            Py_DECREF(out);
            return nullptr;
        }
        PyList_SET_ITEM(out, i, s);
    }
    return out;
}

PyObject* sumo_failed(const std::exception& exc) {
    PyErr_SetString(PyExc_RuntimeError, exc.what());
    return nullptr;
}

double* doubles_at(PyObject* address) {
    return static_cast<double*>(PyLong_AsVoidPtr(address));
}

// init(path) -> 0, -1 if the library at path is not loaded, k > 0 if NAMES[k - 1] is
// missing (another SUMO version or build).
PyObject* init(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    const char* path = nargs == 1 ? PyUnicode_AsUTF8(args[0]) : nullptr;
    if (path == nullptr) return PyErr_Occurred() ? nullptr : PyLong_FromLong(-1);
    void* lib = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
    if (lib == nullptr) return PyLong_FromLong(-1);
    void* f[sizeof(NAMES) / sizeof(NAMES[0])];
    for (size_t k = 0; k < sizeof(NAMES) / sizeof(NAMES[0]); ++k) {
        f[k] = dlsym(lib, NAMES[k]);
        if (f[k] == nullptr) return PyLong_FromLong(static_cast<long>(k) + 1);
    }
    ids_of = reinterpret_cast<IdsFn>(f[0]);
    lane_of = reinterpret_cast<StrFn>(f[1]);
    lane_pos_of = reinterpret_cast<DblFn>(f[2]);
    speed_of = reinterpret_cast<DblFn>(f[3]);
    accel_of = reinterpret_cast<DblFn>(f[4]);
    fuel_of = reinterpret_cast<DblFn>(f[5]);
    set_speed = reinterpret_cast<SetFn>(f[6]);
    time_of = reinterpret_cast<TimeFn>(f[7]);
    departed_of = reinterpret_cast<IdsFn>(f[8]);
    arrived_of = reinterpret_cast<IdsFn>(f[9]);
    return PyLong_FromLong(0);
}

// index(vehicle_ids, lane_ids): read() codes each vehicle by its position in vehicle_ids
// and its lane by its position in lane_ids (a lane not in it: len(lane_ids)); no vehicle
// ids: read() codes nothing. It keeps the str objects: read()'s ids and lanes are those
// (equal strings; a lane not in lane_ids a new one). Each session sets it (the module
// outlives a session).
PyObject* index(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 2) return PyErr_Format(PyExc_TypeError, "index(vehicle_ids, lane_ids)");
    std::vector<std::string> vehicles, lanes;
    if (!names_of(args[0], vehicles) || !names_of(args[1], lanes)) return nullptr;
    vehicle_index.clear();
    lane_index.clear();
    for (PyObject* p : vehicle_str) Py_DECREF(p);
    for (PyObject* p : lane_str) Py_DECREF(p);
    vehicle_str.clear();
    lane_str.clear();
    for (size_t i = 0; i < vehicles.size(); ++i) vehicle_index[vehicles[i]] = i;
    for (size_t i = 0; i < lanes.size(); ++i) lane_index[lanes[i]] = i;
    n_lanes = vehicles.empty() ? -1 : static_cast<long>(lanes.size());
    if (n_lanes >= 0) {
        for (size_t k = 0; k < 2; ++k) {
            std::vector<PyObject*>& keep = k == 0 ? vehicle_str : lane_str;
            PyObject* list = args[k];
            for (Py_ssize_t i = 0; i < PyList_GET_SIZE(list); ++i) {
                PyObject* p = PyList_GET_ITEM(list, i);
                Py_INCREF(p);
                keep.push_back(p);
            }
        }
    }
    Py_RETURN_NONE;
}

// A list of the str of each position's code (codes[i] < strs.size()) or, for a code past
// them, of names[i] decoded.
PyObject* coded_list(const std::vector<std::string>& names, const long* codes,
                     const std::vector<PyObject*>& strs) {
    PyObject* out = PyList_New(static_cast<Py_ssize_t>(names.size()));
    if (out == nullptr) return nullptr;
    for (size_t i = 0; i < names.size(); ++i) {
        PyObject* s;
        if (codes[i] >= 0 && static_cast<size_t>(codes[i]) < strs.size()) {
            s = strs[codes[i]];
            Py_INCREF(s);
        } else {
            s = PyUnicode_DecodeUTF8(names[i].data(), names[i].size(), nullptr);
            if (s == nullptr) {
                Py_DECREF(out);
                return nullptr;
            }
        }
        PyList_SET_ITEM(out, i, s);
    }
    return out;
}

// read(out, codes, cap) -> (time, ids, lanes, departed, arrived): the simulation time,
// every vehicle in the network in getIDList's order and its lane, the vehicles that
// departed and arrived in the last step; lane position, speed and acceleration into rows
// 0, 1, 2 of the float64 (3, cap) block at address out; after index(), each vehicle's
// index and lane code into rows 0, 1 of the int64 (2, cap) block at codes (a vehicle not
// indexed: KeyError). More than cap vehicles: their number, nothing read.
PyObject* read(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 3) return PyErr_Format(PyExc_TypeError, "read(out, codes, cap)");
    double* out = doubles_at(args[0]);
    long* codes = static_cast<long*>(PyLong_AsVoidPtr(args[1]));
    const long cap = PyLong_AsLong(args[2]);
    if (PyErr_Occurred()) return nullptr;
    try {
        const std::vector<std::string> all = ids_of();
        const long n = static_cast<long>(all.size());
        if (n > cap) return PyLong_FromLong(n);
        std::vector<std::string> lanes;
        lanes.reserve(n);
        for (long i = 0; i < n; ++i) {
            const std::string& id = all[i];
            lanes.push_back(lane_of(id));
            out[i] = lane_pos_of(id);
            out[cap + i] = speed_of(id);
            out[2 * cap + i] = accel_of(id);
        }
        if (n_lanes >= 0) {
            for (long i = 0; i < n; ++i) {
                const auto v = vehicle_index.find(all[i]);
                if (v == vehicle_index.end()) {
                    PyErr_SetString(PyExc_KeyError, all[i].c_str());
                    return nullptr;
                }
                codes[i] = v->second;
                const auto ln = lane_index.find(lanes[i]);
                codes[cap + i] = ln == lane_index.end() ? n_lanes : ln->second;
            }
        }
        // every SUMO call before the first Python object: a throw leaks nothing
        const double t = time_of();
        const std::vector<std::string> departed = departed_of(), arrived = arrived_of();
        const bool coded = n_lanes >= 0;
        PyObject* lists[4] = {coded ? coded_list(all, codes, vehicle_str) : str_list(all),
                              coded ? coded_list(lanes, codes + cap, lane_str)
                                    : str_list(lanes),
                              str_list(departed), str_list(arrived)};
        if (!lists[0] || !lists[1] || !lists[2] || !lists[3]) {
            for (PyObject* p : lists) Py_XDECREF(p);
            return nullptr;
        }
        return Py_BuildValue("(dNNNN)", t, lists[0], lists[1], lists[2], lists[3]);
    } catch (const std::exception& exc) {
        return sumo_failed(exc);
    }
}

// fuel(ids, out): fuel consumption (mg/s) of the vehicles ids into the float64s at out.
PyObject* fuel(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 2) return PyErr_Format(PyExc_TypeError, "fuel(ids, out)");
    std::vector<std::string> names;
    if (!names_of(args[0], names)) return nullptr;
    double* out = doubles_at(args[1]);
    if (PyErr_Occurred()) return nullptr;
    try {
        for (size_t i = 0; i < names.size(); ++i) out[i] = fuel_of(names[i]);
    } catch (const std::exception& exc) {
        return sumo_failed(exc);
    }
    Py_RETURN_NONE;
}

// command(ids, v_now, u, dt, hold_v): hold acceleration u[i] over the next step, setSpeed
// to v + u*dt, 0 when that is <= 0 or below hold_v while braking (SumoSession.apply: the
// same IEEE operations, NaN kept, -0.0 -> 0.0; built without contraction into an FMA).
// v_now and u: addresses of float64s.
PyObject* command(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 5) return PyErr_Format(PyExc_TypeError, "command(ids, v_now, u, dt, hold_v)");
    std::vector<std::string> names;
    if (!names_of(args[0], names)) return nullptr;
    const double* v_now = doubles_at(args[1]);
    const double* u = doubles_at(args[2]);
    const double dt = PyFloat_AsDouble(args[3]);
    const double hold_v = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred()) return nullptr;
    try {
        for (size_t i = 0; i < names.size(); ++i) {
            double v = v_now[i] + u[i] * dt;
            if (v <= 0.0 || (v < hold_v && u[i] < 0.0)) v = 0.0;
            set_speed(names[i], v);
        }
    } catch (const std::exception& exc) {
        return sumo_failed(exc);
    }
    Py_RETURN_NONE;
}

PyMethodDef METHODS[] = {
    {"init", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(init)), METH_FASTCALL,
     nullptr},
    {"index", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(index)),
     METH_FASTCALL, nullptr},
    {"read", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(read)), METH_FASTCALL,
     nullptr},
    {"fuel", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(fuel)), METH_FASTCALL,
     nullptr},
    {"command", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(command)),
     METH_FASTCALL, nullptr},
    {nullptr, nullptr, 0, nullptr},
};

PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "sumo_bridge", nullptr, -1, METHODS};

}  // namespace

PyMODINIT_FUNC PyInit_sumo_bridge() { return PyModule_Create(&MODULE); }
