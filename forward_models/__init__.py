"""Forward models of push-manipulated objects (KDE, KDEF, LWPR, tuned PyBullet)."""
