# wiimocapd -> a Godot 4 Skeleton3D, through the VMC protocol (run the daemon with --vmc).
# Attach to a Skeleton3D whose rest pose is a T-pose with humanoid bone names (Godot's
# SkeletonProfileHumanoid: a model imported with "Retarget > Bone Map" uses them). Listens on
# 127.0.0.1:39539. Godot is right-handed like the stream, the character facing +Z, so the VMC
# (Unity) axes are mirrored back: (x, y, z) -> (-x, y, z), (qx, qy, qz, qw) -> (qx, -qy, -qz, qw).
# Each bone gets its world rotation away from the T-pose, so bone rolls need not match.
# Not run by the tests (no Godot 4 here); its Unity-side twin, VmcPose.cs, is.
# MIT licence, like the rest of wiimocapd.
extends Skeleton3D

@export var port: int = 39539

const PARENT := {
	"Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
	"LeftShoulder": "Chest", "LeftUpperArm": "LeftShoulder", "LeftLowerArm": "LeftUpperArm",
	"LeftHand": "LeftLowerArm", "RightShoulder": "Chest", "RightUpperArm": "RightShoulder",
	"RightLowerArm": "RightUpperArm", "RightHand": "RightLowerArm", "LeftUpperLeg": "Hips",
	"LeftLowerLeg": "LeftUpperLeg", "LeftFoot": "LeftLowerLeg", "RightUpperLeg": "Hips",
	"RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg",
}

var _udp := PacketPeerUDP.new()
var _local := {}  # VMC bone name -> Quaternion, T-pose-relative, local to PARENT

func _ready() -> void:
	if _udp.bind(port, "127.0.0.1") != OK:
		push_error("wiimocapd: cannot listen on 127.0.0.1:%d" % port)

func _process(_delta: float) -> void:
	while _udp.get_available_packet_count() > 0:
		_read(_udp.get_packet(), 0)
	if _local.is_empty():
		return
	var desired := {}  # bone index -> global rotation (Quaternion)
	for i in get_bone_count():
		var bone := get_bone_name(i)
		var parent := get_bone_parent(i)
		var rest_global := get_bone_global_rest(i).basis.get_rotation_quaternion()
		var d: Quaternion = _world_delta(bone) if _local.has(bone) else \
			(desired[parent] * get_bone_global_rest(parent).basis.get_rotation_quaternion().inverse() \
			if parent >= 0 else Quaternion.IDENTITY)
		desired[i] = d * rest_global
		var parent_global: Quaternion = desired[parent] if parent >= 0 else Quaternion.IDENTITY
		set_bone_pose_rotation(i, parent_global.inverse() * desired[i])

func _world_delta(bone: String) -> Quaternion:
	var q: Quaternion = _local.get(bone, Quaternion.IDENTITY)
	return _world_delta(PARENT[bone]) * q if PARENT.has(bone) else q

func _read(data: PackedByteArray, depth: int) -> void:
	if depth > 4 or data.size() < 8:
		return
	if data.slice(0, 8).get_string_from_ascii() == "#bundle":
		var i := 16
		while i + 4 <= data.size():
			var size := _int(data, i)
			i += 4
			if size < 0 or i + size > data.size():
				return
			_read(data.slice(i, i + size), depth + 1)
			i += size
		return
	var p := [0]
	var address := _string(data, p)
	var tags := _string(data, p)
	if address != "/VMC/Ext/Bone/Pos" or tags != ",sfffffff":
		return
	var bone := _string(data, p)
	var f := []
	for k in 7:
		f.append(_float(data, p[0]))
		p[0] += 4
	_local[bone] = Quaternion(f[3], -f[4], -f[5], f[6])

func _int(d: PackedByteArray, i: int) -> int:
	var v := (d[i] << 24) | (d[i + 1] << 16) | (d[i + 2] << 8) | d[i + 3]
	return v - (1 << 32) if v >= (1 << 31) else v

func _float(d: PackedByteArray, i: int) -> float:
	var b := PackedByteArray([d[i + 3], d[i + 2], d[i + 1], d[i]])  # big-endian -> little
	return b.decode_float(0)

func _string(d: PackedByteArray, p: Array) -> String:
	var end := p[0]
	while end < d.size() and d[end] != 0:
		end += 1
	var s := d.slice(p[0], end).get_string_from_utf8()
	p[0] = (end + 4) & ~3
	return s
