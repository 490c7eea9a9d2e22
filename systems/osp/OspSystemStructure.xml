<?xml version="1.0" encoding="utf-8"?>
<!--
  turbineshell closed loop for libcosim (OSP-IS system structure).

  Generated from the declared wiring (turbineshell.fmu.wiring.LINKS, which
  orchestration/cosim/master.py exchanges) by
  python -m orchestration.interop.interface_tables: do not edit. Every
  connection is output (first Variable) -> input (second Variable). Sources
  are relative to this file: build them with ./build_fmus.sh first.
  Base step 60 s (OSP-IS times are in seconds; libcosimpy's API uses ns).
  libcosim's fixedStep algorithm is Jacobi: every FMU steps from t_k with the
  outputs of the other FMUs after step k-1; orchestration.cosim.master's
  scheme="jacobi" reproduces it. libcosim initialises the loop only because
  the plant reports its initial state in Initialization Mode. See
  systems/README.md; run with orchestration.interop.ssp.run_osp or
  python -m orchestration.interop.ssp compare osp.
-->
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
    <StartTime>0.0</StartTime>
    <BaseStepSize>60.0</BaseStepSize>
    <Algorithm>fixedStep</Algorithm>
    <Simulators>
        <Simulator name="plant" source="../../build/fmus/TurbineShellPlant.fmu" stepSize="60.0"/>
        <Simulator name="estimator" source="../../build/fmus/ShellDeflectionEstimator.fmu" stepSize="60.0"/>
        <Simulator name="controller" source="../../build/fmus/CascadedShellController.fmu" stepSize="60.0"/>
    </Simulators>
    <Connections>
        <!-- plant -> estimator: upper-half thermocouples (zones 1-10) -> estimator upper nodes 1-10 -->
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_1"/>
            <Variable simulator="estimator" name="T_upper_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_2"/>
            <Variable simulator="estimator" name="T_upper_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_3"/>
            <Variable simulator="estimator" name="T_upper_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_4"/>
            <Variable simulator="estimator" name="T_upper_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_5"/>
            <Variable simulator="estimator" name="T_upper_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_6"/>
            <Variable simulator="estimator" name="T_upper_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_7"/>
            <Variable simulator="estimator" name="T_upper_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_8"/>
            <Variable simulator="estimator" name="T_upper_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_9"/>
            <Variable simulator="estimator" name="T_upper_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_10"/>
            <Variable simulator="estimator" name="T_upper_10"/>
        </VariableConnection>
        <!-- plant -> estimator: lower-half thermocouples (zones 11-20) -> estimator lower nodes 1-10 -->
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_11"/>
            <Variable simulator="estimator" name="T_lower_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_12"/>
            <Variable simulator="estimator" name="T_lower_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_13"/>
            <Variable simulator="estimator" name="T_lower_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_14"/>
            <Variable simulator="estimator" name="T_lower_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_15"/>
            <Variable simulator="estimator" name="T_lower_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_16"/>
            <Variable simulator="estimator" name="T_lower_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_17"/>
            <Variable simulator="estimator" name="T_lower_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_18"/>
            <Variable simulator="estimator" name="T_lower_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_19"/>
            <Variable simulator="estimator" name="T_lower_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_20"/>
            <Variable simulator="estimator" name="T_lower_10"/>
        </VariableConnection>
        <!-- estimator -> controller: deflection estimate at the zone stations -> outer loop -->
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_1"/>
            <Variable simulator="controller" name="y_est_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_2"/>
            <Variable simulator="controller" name="y_est_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_3"/>
            <Variable simulator="controller" name="y_est_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_4"/>
            <Variable simulator="controller" name="y_est_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_5"/>
            <Variable simulator="controller" name="y_est_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_6"/>
            <Variable simulator="controller" name="y_est_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_7"/>
            <Variable simulator="controller" name="y_est_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_8"/>
            <Variable simulator="controller" name="y_est_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_9"/>
            <Variable simulator="controller" name="y_est_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="estimator" name="y_station_10"/>
            <Variable simulator="controller" name="y_est_10"/>
        </VariableConnection>
        <!-- plant -> controller: zone thermocouples -> relays, outer loop, thermocouple check -->
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_1"/>
            <Variable simulator="controller" name="T_zone_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_2"/>
            <Variable simulator="controller" name="T_zone_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_3"/>
            <Variable simulator="controller" name="T_zone_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_4"/>
            <Variable simulator="controller" name="T_zone_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_5"/>
            <Variable simulator="controller" name="T_zone_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_6"/>
            <Variable simulator="controller" name="T_zone_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_7"/>
            <Variable simulator="controller" name="T_zone_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_8"/>
            <Variable simulator="controller" name="T_zone_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_9"/>
            <Variable simulator="controller" name="T_zone_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_10"/>
            <Variable simulator="controller" name="T_zone_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_11"/>
            <Variable simulator="controller" name="T_zone_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_12"/>
            <Variable simulator="controller" name="T_zone_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_13"/>
            <Variable simulator="controller" name="T_zone_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_14"/>
            <Variable simulator="controller" name="T_zone_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_15"/>
            <Variable simulator="controller" name="T_zone_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_16"/>
            <Variable simulator="controller" name="T_zone_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_17"/>
            <Variable simulator="controller" name="T_zone_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_18"/>
            <Variable simulator="controller" name="T_zone_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_19"/>
            <Variable simulator="controller" name="T_zone_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_20"/>
            <Variable simulator="controller" name="T_zone_20"/>
        </VariableConnection>
        <!-- plant -> controller: heater power feedback -> heater-fault detection (accommodation) -->
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_1"/>
            <Variable simulator="controller" name="P_heater_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_2"/>
            <Variable simulator="controller" name="P_heater_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_3"/>
            <Variable simulator="controller" name="P_heater_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_4"/>
            <Variable simulator="controller" name="P_heater_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_5"/>
            <Variable simulator="controller" name="P_heater_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_6"/>
            <Variable simulator="controller" name="P_heater_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_7"/>
            <Variable simulator="controller" name="P_heater_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_8"/>
            <Variable simulator="controller" name="P_heater_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_9"/>
            <Variable simulator="controller" name="P_heater_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_10"/>
            <Variable simulator="controller" name="P_heater_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_11"/>
            <Variable simulator="controller" name="P_heater_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_12"/>
            <Variable simulator="controller" name="P_heater_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_13"/>
            <Variable simulator="controller" name="P_heater_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_14"/>
            <Variable simulator="controller" name="P_heater_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_15"/>
            <Variable simulator="controller" name="P_heater_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_16"/>
            <Variable simulator="controller" name="P_heater_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_17"/>
            <Variable simulator="controller" name="P_heater_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_18"/>
            <Variable simulator="controller" name="P_heater_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_19"/>
            <Variable simulator="controller" name="P_heater_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="P_heater_20"/>
            <Variable simulator="controller" name="P_heater_20"/>
        </VariableConnection>
        <!-- controller -> plant (Boolean): relay commands -> heaters -->
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_1"/>
            <Variable simulator="plant" name="heater_cmd_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_2"/>
            <Variable simulator="plant" name="heater_cmd_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_3"/>
            <Variable simulator="plant" name="heater_cmd_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_4"/>
            <Variable simulator="plant" name="heater_cmd_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_5"/>
            <Variable simulator="plant" name="heater_cmd_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_6"/>
            <Variable simulator="plant" name="heater_cmd_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_7"/>
            <Variable simulator="plant" name="heater_cmd_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_8"/>
            <Variable simulator="plant" name="heater_cmd_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_9"/>
            <Variable simulator="plant" name="heater_cmd_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_10"/>
            <Variable simulator="plant" name="heater_cmd_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_11"/>
            <Variable simulator="plant" name="heater_cmd_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_12"/>
            <Variable simulator="plant" name="heater_cmd_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_13"/>
            <Variable simulator="plant" name="heater_cmd_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_14"/>
            <Variable simulator="plant" name="heater_cmd_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_15"/>
            <Variable simulator="plant" name="heater_cmd_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_16"/>
            <Variable simulator="plant" name="heater_cmd_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_17"/>
            <Variable simulator="plant" name="heater_cmd_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_18"/>
            <Variable simulator="plant" name="heater_cmd_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_19"/>
            <Variable simulator="plant" name="heater_cmd_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="heater_cmd_20"/>
            <Variable simulator="plant" name="heater_cmd_20"/>
        </VariableConnection>
        <!-- plant -> controller: blanket thermocouples -> over-temperature cutout -->
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_1"/>
            <Variable simulator="controller" name="T_blanket_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_2"/>
            <Variable simulator="controller" name="T_blanket_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_3"/>
            <Variable simulator="controller" name="T_blanket_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_4"/>
            <Variable simulator="controller" name="T_blanket_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_5"/>
            <Variable simulator="controller" name="T_blanket_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_6"/>
            <Variable simulator="controller" name="T_blanket_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_7"/>
            <Variable simulator="controller" name="T_blanket_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_8"/>
            <Variable simulator="controller" name="T_blanket_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_9"/>
            <Variable simulator="controller" name="T_blanket_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_10"/>
            <Variable simulator="controller" name="T_blanket_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_11"/>
            <Variable simulator="controller" name="T_blanket_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_12"/>
            <Variable simulator="controller" name="T_blanket_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_13"/>
            <Variable simulator="controller" name="T_blanket_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_14"/>
            <Variable simulator="controller" name="T_blanket_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_15"/>
            <Variable simulator="controller" name="T_blanket_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_16"/>
            <Variable simulator="controller" name="T_blanket_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_17"/>
            <Variable simulator="controller" name="T_blanket_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_18"/>
            <Variable simulator="controller" name="T_blanket_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_19"/>
            <Variable simulator="controller" name="T_blanket_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_blanket_20"/>
            <Variable simulator="controller" name="T_blanket_20"/>
        </VariableConnection>
        <!-- controller -> plant (Boolean): isolation-contactor commands -> contactors (with the plant's isolation_contactors) -->
        <VariableConnection>
            <Variable simulator="controller" name="isolate_1"/>
            <Variable simulator="plant" name="isolate_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_2"/>
            <Variable simulator="plant" name="isolate_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_3"/>
            <Variable simulator="plant" name="isolate_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_4"/>
            <Variable simulator="plant" name="isolate_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_5"/>
            <Variable simulator="plant" name="isolate_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_6"/>
            <Variable simulator="plant" name="isolate_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_7"/>
            <Variable simulator="plant" name="isolate_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_8"/>
            <Variable simulator="plant" name="isolate_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_9"/>
            <Variable simulator="plant" name="isolate_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_10"/>
            <Variable simulator="plant" name="isolate_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_11"/>
            <Variable simulator="plant" name="isolate_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_12"/>
            <Variable simulator="plant" name="isolate_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_13"/>
            <Variable simulator="plant" name="isolate_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_14"/>
            <Variable simulator="plant" name="isolate_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_15"/>
            <Variable simulator="plant" name="isolate_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_16"/>
            <Variable simulator="plant" name="isolate_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_17"/>
            <Variable simulator="plant" name="isolate_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_18"/>
            <Variable simulator="plant" name="isolate_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_19"/>
            <Variable simulator="plant" name="isolate_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="controller" name="isolate_20"/>
            <Variable simulator="plant" name="isolate_20"/>
        </VariableConnection>
        <!-- plant -> controller: end-cell thermocouples -> the deflection estimate's end cells (with the controller's end_cell_thermocouples) -->
        <VariableConnection>
            <Variable simulator="plant" name="T_end_1"/>
            <Variable simulator="controller" name="T_end_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_end_2"/>
            <Variable simulator="controller" name="T_end_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_end_3"/>
            <Variable simulator="controller" name="T_end_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_end_4"/>
            <Variable simulator="controller" name="T_end_4"/>
        </VariableConnection>
        <!-- plant -> controller: the zones' temperatures -> the second elements of duplex thermocouples (with the controller's duplex_thermocouples; each element through its own faults) -->
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_1"/>
            <Variable simulator="controller" name="T_zone2_1"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_2"/>
            <Variable simulator="controller" name="T_zone2_2"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_3"/>
            <Variable simulator="controller" name="T_zone2_3"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_4"/>
            <Variable simulator="controller" name="T_zone2_4"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_5"/>
            <Variable simulator="controller" name="T_zone2_5"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_6"/>
            <Variable simulator="controller" name="T_zone2_6"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_7"/>
            <Variable simulator="controller" name="T_zone2_7"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_8"/>
            <Variable simulator="controller" name="T_zone2_8"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_9"/>
            <Variable simulator="controller" name="T_zone2_9"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_10"/>
            <Variable simulator="controller" name="T_zone2_10"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_11"/>
            <Variable simulator="controller" name="T_zone2_11"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_12"/>
            <Variable simulator="controller" name="T_zone2_12"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_13"/>
            <Variable simulator="controller" name="T_zone2_13"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_14"/>
            <Variable simulator="controller" name="T_zone2_14"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_15"/>
            <Variable simulator="controller" name="T_zone2_15"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_16"/>
            <Variable simulator="controller" name="T_zone2_16"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_17"/>
            <Variable simulator="controller" name="T_zone2_17"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_18"/>
            <Variable simulator="controller" name="T_zone2_18"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_19"/>
            <Variable simulator="controller" name="T_zone2_19"/>
        </VariableConnection>
        <VariableConnection>
            <Variable simulator="plant" name="T_zone_20"/>
            <Variable simulator="controller" name="T_zone2_20"/>
        </VariableConnection>
    </Connections>
</OspSystemStructure>
