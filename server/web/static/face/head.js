// The head's turn (lipsynch.common.head_pose and client/face/head_turn.py): a pose's head_yaw,
// head_pitch and head_roll (degrees) as the rotation the face's vertex shader applies about the neck.
//   yaw about y (+: the face turns to the viewer's right), pitch about x (+: the chin up),
//   roll about z (+: counter-clockwise as the viewer sees it); R = Ry(yaw) Rx(-pitch) Rz(roll).

export const HEAD_KEYS = ["head_yaw", "head_pitch", "head_roll"];
const DEG = Math.PI / 180;

/** { muscles, head }: the pose without its head keys, and its rotation (row-major 3x3) or null. */
export function splitHead(pose) {
  let yaw = 0, pitch = 0, roll = 0, found = false;
  const muscles = {};
  for (const [k, v] of Object.entries(pose)) {
    if (k === "head_yaw") { yaw = Number(v); found = true; } else if (k === "head_pitch") { pitch = Number(v); found = true; } else if (k === "head_roll") { roll = Number(v); found = true; } else muscles[k] = v;
  }
  const head = found && (yaw !== 0 || pitch !== 0 || roll !== 0) ? headRotation(yaw, pitch, roll) : null;
  return { muscles, head };
}

/** The rotation as rows [r00, r01, r02, r10, ...], the same products in the same order as Python's. */
export function headRotation(yaw, pitch, roll) {
  const cy = Math.cos(yaw * DEG), sy = Math.sin(yaw * DEG);
  const cp = Math.cos(-pitch * DEG), sp = Math.sin(-pitch * DEG);
  const cr = Math.cos(roll * DEG), sr = Math.sin(roll * DEG);
  const a = [[cr, -sr, 0], [cp * sr, cp * cr, -sp], [sp * sr, sp * cr, cp]];
  return [
    cy * a[0][0] + sy * a[2][0], cy * a[0][1] + sy * a[2][1], cy * a[0][2] + sy * a[2][2],
    a[1][0], a[1][1], a[1][2],
    -sy * a[0][0] + cy * a[2][0], -sy * a[0][1] + cy * a[2][1], -sy * a[0][2] + cy * a[2][2],
  ];
}
