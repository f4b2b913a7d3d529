"""Field-by-field comparison of decoded messages, reported as paths (`msg.pose.covariance[3]`)."""


def differences(want, got, path="msg"):
    """Every place where `got` differs from `want`: exact equality, floats included.

    Both sides are plain dicts / lists / scalars (convert messages first). A bool never
    equals an int here, so a bool field decoded as 0/1 is reported.
    """
    if isinstance(want, dict) and isinstance(got, dict):
        out = []
        for key in sorted(set(want) | set(got)):
            if key not in got:
                out.append(f"{path}.{key}: missing")
            elif key not in want:
                out.append(f"{path}.{key}: unexpected ({got[key]!r})")
            else:
                out += differences(want[key], got[key], f"{path}.{key}")
        return out
    if isinstance(want, (list, tuple)) and isinstance(got, (list, tuple)):
        if len(want) != len(got):
            return [f"{path}: length {len(got)} != {len(want)}"]
        out = []
        for i, (w, g) in enumerate(zip(want, got)):
            out += differences(w, g, f"{path}[{i}]")
        return out
    if type(want) is bool or type(got) is bool:
        return [] if want is got else [f"{path}: {got!r} != {want!r}"]
    if want == got and type(want) is not dict and type(got) is not dict:
        return []
    return [f"{path}: {got!r} != {want!r}"]
