// The two things fovea needs from libcamera's C++ API that the `libcamera` crate 0.3 does
// not bind: a camera's control descriptions (ControlInfoMap: id, name, type, min, max,
// default) so configured controls are checked against their ranges, and setting a control
// by numeric id (the crate only sets controls by Rust type). Compiled by build.rs with the
// `libcamera` feature only; called from src/source/libcamera.rs. No exceptions escape:
// nothing here throws (no allocation beyond the caller's buffer, no .at()).
#include <libcamera/controls.h>

#include <cerrno>
#include <cstddef>
#include <cstdint>

using namespace libcamera;

extern "C" {

// Kinds fovea distinguishes; keep in sync with `Kind` in libcamera.rs.
enum { FOVEA_LC_OTHER = 0, FOVEA_LC_BOOL = 1, FOVEA_LC_INT = 2, FOVEA_LC_FLOAT = 3 };

struct fovea_lc_control {
	uint32_t id;
	uint32_t kind;
	const char *name; // static storage (the ControlId), valid for the process
	double min;
	double max;
	double def;
	uint32_t is_array; // the default value is an array (e.g. FrameDurationLimits)
	uint32_t n_values; // a list of allowed values instead of a range
};

static uint32_t kind_of(ControlType t)
{
	switch (t) {
	case ControlTypeBool:
		return FOVEA_LC_BOOL;
	case ControlTypeByte:
	case ControlTypeInteger32:
	case ControlTypeInteger64:
		return FOVEA_LC_INT;
	case ControlTypeFloat:
		return FOVEA_LC_FLOAT;
	default:
		return FOVEA_LC_OTHER;
	}
}

// A scalar value as a double (the first element of an array); 0 for other types.
static double as_double(const ControlValue &v)
{
	if (v.isNone() || v.numElements() == 0)
		return 0.0;
	const void *p = v.data().data();
	switch (v.type()) {
	case ControlTypeBool:
		return *static_cast<const bool *>(p) ? 1.0 : 0.0;
	case ControlTypeByte:
		return *static_cast<const uint8_t *>(p);
	case ControlTypeInteger32:
		return *static_cast<const int32_t *>(p);
	case ControlTypeInteger64:
		return static_cast<double>(*static_cast<const int64_t *>(p));
	case ControlTypeFloat:
		return *static_cast<const float *>(p);
	default:
		return 0.0;
	}
}

// Fill up to `cap` entries of `out`; returns how many controls the map has.
size_t fovea_lc_controls(const void *map, struct fovea_lc_control *out, size_t cap)
{
	if (!map)
		return 0;
	const ControlInfoMap &m = *static_cast<const ControlInfoMap *>(map);
	size_t i = 0;
	for (const auto &[id, info] : m) {
		if (out && i < cap && id) {
			struct fovea_lc_control &c = out[i];
			c.id = id->id();
			c.kind = kind_of(id->type());
			c.name = id->name().c_str();
			c.min = as_double(info.min());
			c.max = as_double(info.max());
			c.def = as_double(info.def());
			c.is_array = info.def().isArray() || info.min().isArray() ? 1 : 0;
			c.n_values = static_cast<uint32_t>(info.values().size());
		}
		i++;
	}
	return i;
}

// Set control `id` (described in `map`) in `list` to `value`, converted to the control's
// own type. -ENOENT: not in the map; -EINVAL: not a scalar bool/integer/float control.
int fovea_lc_set(const void *map, void *list, uint32_t id, double value)
{
	if (!map || !list)
		return -EINVAL;
	const ControlInfoMap &m = *static_cast<const ControlInfoMap *>(map);
	auto it = m.find(id);
	if (it == m.end() || !it->first)
		return -ENOENT;
	ControlList &l = *static_cast<ControlList *>(list);
	switch (it->first->type()) {
	case ControlTypeBool:
		l.set(id, ControlValue(value != 0.0));
		return 0;
	case ControlTypeByte:
		l.set(id, ControlValue(static_cast<uint8_t>(value)));
		return 0;
	case ControlTypeInteger32:
		l.set(id, ControlValue(static_cast<int32_t>(value)));
		return 0;
	case ControlTypeInteger64:
		l.set(id, ControlValue(static_cast<int64_t>(value)));
		return 0;
	case ControlTypeFloat:
		l.set(id, ControlValue(static_cast<float>(value)));
		return 0;
	default:
		return -EINVAL;
	}
}

// Set an Integer64 array control of two elements (FrameDurationLimits: min, max in µs).
int fovea_lc_set_i64_pair(const void *map, void *list, uint32_t id, int64_t a, int64_t b)
{
	if (!map || !list)
		return -EINVAL;
	const ControlInfoMap &m = *static_cast<const ControlInfoMap *>(map);
	auto it = m.find(id);
	if (it == m.end() || !it->first)
		return -ENOENT;
	if (it->first->type() != ControlTypeInteger64)
		return -EINVAL;
	const int64_t pair[2] = { a, b };
	static_cast<ControlList *>(list)->set(id, ControlValue(Span<const int64_t>(pair, 2)));
	return 0;
}

} // extern "C"
