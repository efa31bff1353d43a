#include "drv_common.h"

const char *drv_health_name(drv_health h)
{
    switch (h) {
    case DRV_HEALTH_INIT: return "init";
    case DRV_HEALTH_OK: return "ok";
    case DRV_HEALTH_ABSENT: return "absent";
    case DRV_HEALTH_WRONG_ID: return "wrong-id";
    case DRV_HEALTH_STALE: return "stale";
    case DRV_HEALTH_STUCK: return "stuck";
    case DRV_HEALTH_BUS_ERROR: return "bus-error";
    }
    return "unknown";
}
